"""Packing of :class:`~softarm.twin.params.TwinParams` into the flat array the compiled loop reads.

Conversions to SI happen here, once: bar -> Pa, degrees -> rad, litres -> m³, Hz -> rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from softarm.arm_spec import (
    PAPER_ANGLES_DEG,
    UPRIGHT,
    gravity_direction,
    lever_directions,
)
from softarm.twin import pidx
from softarm.twin.params import (
    Actuation,
    Disturbances,
    Effects,
    Gripper,
    Joint,
    Mechanics,
    MotionCapture,
    Pneumatics,
    Scene,
    TwinParams,
)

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
    h = 1.0 / inner_rate_hz
    values = {
        **_mechanics(params.mechanics),
        **_joint(params.joint, params.mechanics),
        **_actuation(params.actuation),
        **_pneumatics(params.pneumatics),
        **_gripper(params.gripper),
        **_scene(params.scene),
        **_disturbances(params.disturbances, h),
        **_effects(params.effects),
        **_mocap(params.mocap, inner_rate_hz),
        "NSUB": params.substeps,
        "H": h,
        "PMAX": max_pressure_bar * BAR,
        "PTRIP": trip_pressure_bar * BAR,
        # fault injection (simulation only; see softarm.twin.faults): off
        "LEAK_C": 0.0,
        "LEAK_CH": -1.0,
        "SAT_CH": -1.0,
        "PNAN_CH": -1.0,
    }
    v = np.zeros(NP)
    for name, value in values.items():
        v[IDX[name]] = value
    return v


def _mechanics(m: Mechanics) -> dict[str, float]:
    """Link, axial slide and joint limits."""
    w_ax = 2 * math.pi * m.axial_freq_hz
    return {
        "M": m.link_mass_kg,
        "R0": m.radius_m,
        "AX_GAIN": m.axial_gain_m_per_bar / BAR,
        "AX_PREF": m.axial_ref_pressure_bar * BAR,
        "AX_K": m.link_mass_kg * w_ax**2,
        "AX_C": 2 * m.axial_zeta * m.link_mass_kg * w_ax,
        "G": m.gravity_m_s2,
        "QLIM": math.radians(m.joint_limit_deg),
        "KLIM": m.limit_stiffness_nm_rad,
        "CLIM": m.limit_damping_nms_rad,
        **_geometry(m),
    }


def _geometry(m: Mechanics) -> dict[str, float]:
    """Bellows lever directions c_i = (sin φ_i, −cos φ_i) and the unit gravity direction."""
    lev = lever_directions(m.bellows_angles_deg)
    g_dir = gravity_direction(m.orientation)
    out = {
        "BELLOWS_PAPER": float(tuple(m.bellows_angles_deg) == PAPER_ANGLES_DEG),
        "GRAV_UPRIGHT": float(g_dir == UPRIGHT),
    }
    for i in range(3):
        out[f"LEV_A{i}"] = float(lev[0, i])
        out[f"LEV_B{i}"] = float(lev[1, i])
        out["GDIR_" + "XYZ"[i]] = g_dir[i]
    return out


def _joint(j: Joint, m: Mechanics) -> dict[str, float]:
    """Joint stiffness, the two Prony branches and the flexible link mode."""
    k_ref = j.stiffness_base_nm_rad + j.stiffness_per_bar_nm_rad * m.axial_ref_pressure_bar
    fr = list(j.prony_fractions) + [0.0] * (2 - len(j.prony_fractions))
    ts = list(j.prony_taus_s) + [1.0] * (2 - len(j.prony_taus_s))
    mu = j.flex_inertia_fraction
    j0 = (m.link_mass_kg / 4.0) * m.radius_m**2
    w_f = 2 * math.pi * j.flex_freq_hz
    j_red = mu * (1 - mu) * j0  # reduced inertia of the free-free two-inertia mode
    return {
        "KM": j.stiffness_base_nm_rad,
        "KAPPA": j.stiffness_per_bar_nm_rad / BAR,
        "C3": j.cubic_stiffening,
        "DAMP": j.damping_nms_rad,
        "PK1": fr[0] * k_ref,
        "PT1": ts[0],
        "PK2": fr[1] * k_ref,
        "PT2": ts[1],
        "FLEX_K": w_f**2 * j_red,
        "FLEX_C": 2 * j.flex_zeta * w_f * j_red,
        "FLEX_MU": mu,
    }


def _actuation(a: Actuation) -> dict[str, float]:
    """Bellows torque gain and geometry."""
    return {
        "ETA": a.eta_nm_per_bar / BAR,
        "ETA_SHRINK": a.eta_shrink_at_limit,
        "V0": a.bellows_volume_l * 1e-3,
        "A_AX": a.bellows_axial_area_m2,
    }


def _pneumatics(pn: Pneumatics) -> dict[str, float]:
    """Supply, ISO 6358 valve flow, polytropic exponents, spool and pressure sensors."""
    patm = pn.atmosphere_bar_abs * BAR
    return {
        "PSUP": pn.supply_pressure_bar * BAR + patm,
        "PATM": patm,
        "TEMP": pn.temperature_k,
        "CSON": pn.sonic_conductance_dm3_s_bar * 1e-3 / BAR,
        "BCRIT": pn.critical_ratio,
        "PR_LAM": pn.laminar_ratio,
        "K_IN": pn.polytropic_in,
        "K_OUT": pn.polytropic_out,
        "K_VOL": pn.polytropic_volume,
        "SP_W": 2 * math.pi * pn.spool_freq_hz,
        "SP_Z": pn.spool_zeta,
        "SP_DB": pn.spool_deadband,
        "SENS_NOISE": pn.sensor_noise_bar * BAR,
        "SENS_Q": pn.sensor_range_bar * BAR / 2**pn.sensor_bits,
    }


def _gripper(g: Gripper) -> dict[str, float]:
    """Suction cup: vacuum, ejection, release and seal tolerances."""
    return {
        "A_CUP": math.pi * (g.cup_diameter_m / 2) ** 2,
        "PVAC": g.vacuum_bar * BAR,
        "TAU_VAC": g.vacuum_tau_s,
        "PV_OPEN": g.unsealed_vacuum_bar * BAR,
        "PV_EJ": g.eject_bar * BAR,
        "TAU_EJ": g.eject_tau_s,
        "TAU_REL": g.passive_release_tau_s,
        "PV_RELEASE": g.release_threshold_bar * BAR,
        "EJ_IMPULSE": g.eject_impulse_ns,
        "SEAL_LAT": g.seal_lateral_tol_m,
        "SEAL_TILT": math.radians(g.seal_tilt_tol_deg),
        "SEAL_F": g.seal_min_force_n,
    }


def _scene(s: Scene) -> dict[str, float]:
    """The object on the tray and the tray's geometry."""
    return {
        "OBJ_MASS": s.object_mass_kg,
        "OBJ_A": math.radians(s.pick_alpha_deg),
        "OBJ_B": math.radians(s.pick_beta_deg),
        "OBJ_R": s.object_face_radius_m,
        "K_CONTACT": s.contact_stiffness_n_m,
        "SLOT_W": math.radians(s.tray_slot_halfwidth_deg),
        "TRAY_W": math.radians(s.tray_halfwidth_deg),
        "RIM": math.radians(s.tray_rim_deg),
        "OBJ_HALF": 0.02,
    }


def _disturbances(dist: Disturbances, h: float) -> dict[str, float]:
    """Torque noise and supply ripple, with the per-trial factors at their nominal 1."""
    return {
        "TN_SIGMA": dist.torque_noise_nm if dist.enabled else 0.0,
        "TN_A": math.exp(-2 * math.pi * dist.torque_noise_corner_hz * h),
        "RIPPLE_AMP": 0.0,
        "RIPPLE_W": 2 * math.pi * dist.supply_ripple_hz,
        "ETA_FACTOR": 1.0,
        "VAC_TAU_FACTOR": 1.0,
        "EJ_FACTOR": 1.0,
    }


def _effects(e: Effects) -> dict[str, float]:
    """The switches of the modelled effects, as 1.0 (on) or 0.0 (off)."""
    flags = {
        "E_GRAV": e.gravity,
        "E_PNEU": e.pneumatics,
        "E_VOL": e.volume_change,
        "E_KP": e.stiffness_from_pressure,
        "E_CUBIC": e.cubic_stiffening,
        "E_SHRINK": e.eta_shrink,
        "E_VE": e.viscoelastic,
        "E_FLEX": e.flex_mode,
        "E_AXIAL": e.axial,
        "E_LIM": e.joint_limits,
        "E_SNOISE": e.sensor_noise,
        "E_DAMP": e.damping,
        "E_MNOISE": e.mocap_noise,
        "E_MDROP": e.mocap_dropouts,
    }
    return {name: 1.0 if on else 0.0 for name, on in flags.items()}


def _mocap(mc: MotionCapture, inner_rate_hz: int) -> dict[str, float]:
    """Motion capture: frame interval and latency in inner ticks, noise and dropouts."""
    return {
        "MOCAP_EVERY": inner_rate_hz // mc.rate_hz,
        "MOCAP_LAT": round(mc.latency_ms * 1e-3 * inner_rate_hz),
        "MARKER_NOISE": mc.marker_noise_mm * 1e-3,
        "DROP_P": mc.dropout_probability,
    }
