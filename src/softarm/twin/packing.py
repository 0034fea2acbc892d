"""Packing of :class:`~softarm.twin.params.TwinParams` into the flat array the compiled loop reads.

Conversions to SI happen here, once: bar -> Pa, degrees -> rad, litres -> m³, Hz -> rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from softarm.twin import pidx
from softarm.twin.params import TwinParams

BAR = 1e5  # Pa per bar
RHO0 = 1.185  # ANR reference air density for ISO 6358 [kg/m³] (20 °C, 1 atm, 65 % RH)
T0 = 293.15  # ISO 6358 reference temperature [K]
R_AIR = 287.05  # specific gas constant of air [J/(kg·K)]

IDX: dict[str, int] = {n: i for i, n in enumerate(pidx.NAMES)}
NP = pidx.NP


def pack(
    params: TwinParams,
    inner_rate_hz: int,
    max_pressure_bar: float,
    trip_pressure_bar: float,
) -> NDArray[np.float64]:
    """Pack the nominal parameters (no disturbances) into a flat float64 vector [SI]."""
    m, j, a, pn = params.mechanics, params.joint, params.actuation, params.pneumatics
    g, s, dist, e, mc = (
        params.gripper,
        params.scene,
        params.disturbances,
        params.effects,
        params.mocap,
    )
    v = np.zeros(NP)

    def put(name: str, value: float) -> None:
        v[IDX[name]] = value

    put("M", m.link_mass_kg)
    put("R0", m.radius_m)
    put("AX_GAIN", m.axial_gain_m_per_bar / BAR)
    put("AX_PREF", m.axial_ref_pressure_bar * BAR)
    w_ax = 2 * math.pi * m.axial_freq_hz
    put("AX_K", m.link_mass_kg * w_ax**2)
    put("AX_C", 2 * m.axial_zeta * m.link_mass_kg * w_ax)
    put("G", m.gravity_m_s2)
    put("QLIM", math.radians(m.joint_limit_deg))
    put("KLIM", m.limit_stiffness_nm_rad)
    put("CLIM", m.limit_damping_nms_rad)
    put("KM", j.stiffness_base_nm_rad)
    put("KAPPA", j.stiffness_per_bar_nm_rad / BAR)
    put("C3", j.cubic_stiffening)
    put("DAMP", j.damping_nms_rad)
    k_ref = j.stiffness_base_nm_rad + j.stiffness_per_bar_nm_rad * m.axial_ref_pressure_bar
    fr = list(j.prony_fractions) + [0.0] * (2 - len(j.prony_fractions))
    ts = list(j.prony_taus_s) + [1.0] * (2 - len(j.prony_taus_s))
    put("PK1", fr[0] * k_ref)
    put("PT1", ts[0])
    put("PK2", fr[1] * k_ref)
    put("PT2", ts[1])
    mu = j.flex_inertia_fraction
    j0 = (m.link_mass_kg / 4.0) * m.radius_m**2
    w_f = 2 * math.pi * j.flex_freq_hz
    j_red = mu * (1 - mu) * j0  # reduced inertia of the free-free two-inertia mode
    put("FLEX_K", w_f**2 * j_red)
    put("FLEX_C", 2 * j.flex_zeta * w_f * j_red)
    put("FLEX_MU", mu)
    put("ETA", a.eta_nm_per_bar / BAR)
    put("ETA_SHRINK", a.eta_shrink_at_limit)
    put("V0", a.bellows_volume_l * 1e-3)
    put("A_AX", a.bellows_axial_area_m2)
    patm = pn.atmosphere_bar_abs * BAR
    put("PSUP", pn.supply_pressure_bar * BAR + patm)
    put("PATM", patm)
    put("TEMP", pn.temperature_k)
    put("CSON", pn.sonic_conductance_dm3_s_bar * 1e-3 / BAR)
    put("BCRIT", pn.critical_ratio)
    put("PR_LAM", pn.laminar_ratio)
    put("K_IN", pn.polytropic_in)
    put("K_OUT", pn.polytropic_out)
    put("K_VOL", pn.polytropic_volume)
    put("SP_W", 2 * math.pi * pn.spool_freq_hz)
    put("SP_Z", pn.spool_zeta)
    put("SP_DB", pn.spool_deadband)
    put("SENS_NOISE", pn.sensor_noise_bar * BAR)
    put("SENS_Q", pn.sensor_range_bar * BAR / 2**pn.sensor_bits)
    put("A_CUP", math.pi * (g.cup_diameter_m / 2) ** 2)
    put("PVAC", g.vacuum_bar * BAR)
    put("TAU_VAC", g.vacuum_tau_s)
    put("PV_OPEN", g.unsealed_vacuum_bar * BAR)
    put("PV_EJ", g.eject_bar * BAR)
    put("TAU_EJ", g.eject_tau_s)
    put("TAU_REL", g.passive_release_tau_s)
    put("PV_RELEASE", g.release_threshold_bar * BAR)
    put("EJ_IMPULSE", g.eject_impulse_ns)
    put("SEAL_LAT", g.seal_lateral_tol_m)
    put("SEAL_TILT", math.radians(g.seal_tilt_tol_deg))
    put("SEAL_F", g.seal_min_force_n)
    put("OBJ_MASS", s.object_mass_kg)
    put("OBJ_A", math.radians(s.pick_alpha_deg))
    put("OBJ_B", math.radians(s.pick_beta_deg))
    put("OBJ_R", s.object_face_radius_m)
    put("K_CONTACT", s.contact_stiffness_n_m)
    put("SLOT_W", math.radians(s.tray_slot_halfwidth_deg))
    put("TRAY_W", math.radians(s.tray_halfwidth_deg))
    put("RIM", math.radians(s.tray_rim_deg))
    put("OBJ_HALF", 0.02)
    h = 1.0 / inner_rate_hz
    put("TN_SIGMA", dist.torque_noise_nm if dist.enabled else 0.0)
    put("TN_A", math.exp(-2 * math.pi * dist.torque_noise_corner_hz * h))
    put("RIPPLE_AMP", 0.0)
    put("RIPPLE_W", 2 * math.pi * dist.supply_ripple_hz)
    put("ETA_FACTOR", 1.0)
    put("VAC_TAU_FACTOR", 1.0)
    put("EJ_FACTOR", 1.0)
    for flag, on in (
        ("E_GRAV", e.gravity),
        ("E_PNEU", e.pneumatics),
        ("E_VOL", e.volume_change),
        ("E_KP", e.stiffness_from_pressure),
        ("E_CUBIC", e.cubic_stiffening),
        ("E_SHRINK", e.eta_shrink),
        ("E_VE", e.viscoelastic),
        ("E_FLEX", e.flex_mode),
        ("E_AXIAL", e.axial),
        ("E_LIM", e.joint_limits),
        ("E_SNOISE", e.sensor_noise),
        ("E_DAMP", e.damping),
        ("E_MNOISE", e.mocap_noise),
        ("E_MDROP", e.mocap_dropouts),
    ):
        put(flag, 1.0 if on else 0.0)
    every = inner_rate_hz // mc.rate_hz
    put("MOCAP_EVERY", every)
    put("MOCAP_LAT", round(mc.latency_ms * 1e-3 * inner_rate_hz))
    put("MARKER_NOISE", mc.marker_noise_mm * 1e-3)
    put("DROP_P", mc.dropout_probability)
    put("NSUB", params.substeps)
    put("H", h)
    put("PMAX", max_pressure_bar * BAR)
    put("PTRIP", trip_pressure_bar * BAR)
    put("LEAK_C", 0.0)
    # fault injection (simulation only; see softarm.backends.faults): off
    for name in ("LEAK_CH", "SAT_CH", "PNAN_CH"):
        put(name, -1.0)
    return v
