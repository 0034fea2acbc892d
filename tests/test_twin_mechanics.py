"""Twin mechanics: small-angle limit vs the paper's model, energy conservation, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from softarm.allocation import xi
from softarm.backends.base import Command
from softarm.sim.backend import SimBackend
from softarm.simconfig import load_config
from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin.core import NWORK, advance
from tests.conftest import quiet_overrides

IDEAL = [
    *quiet_overrides(),
    "twin.effects.pneumatics=false",
    "twin.effects.gravity=false",
    "twin.effects.cubic_stiffening=false",
    "twin.effects.eta_shrink=false",
    "twin.effects.viscoelastic=false",
    "twin.effects.flex_mode=false",
    "twin.effects.axial=false",
    "twin.effects.stiffness_from_pressure=false",
    "twin.effects.volume_change=false",
]


def test_small_angle_limit_is_the_paper_linear_model() -> None:
    """With pneumatics ideal and the nonlinear effects off, α follows the ZOH-discretised
    η/(J s² + d s + k) of the paper (eq. 11) driven by the held Δp_α."""
    cfg = load_config(overrides=IDEAL)
    sim = SimBackend(cfg)
    pbar = 1.0
    sim.reset(np.array(xi(pbar, 0.0, 0.0)).reshape(3), settle_s=0.0)
    n = 150
    rng = np.random.default_rng(1)
    dpa = 0.02 * rng.standard_normal(n)
    alpha = []
    for k in range(n):
        sim.step(Command(np.array(xi(pbar + 0.05, dpa[k], 0.0)).reshape(3)))
        alpha.append(sim.truth.alpha_rad)
    tw = cfg.twin
    j = tw.mechanics.link_mass_kg / 4 * tw.mechanics.radius_m**2
    k_st = tw.joint.stiffness_base_nm_rad + tw.joint.stiffness_per_bar_nm_rad * 1.0
    d = tw.joint.damping_nms_rad
    eta = tw.actuation.eta_nm_per_bar
    a = np.array([[0, 1], [-k_st / j, -d / j]])
    b = np.array([[0], [eta / j]])
    m = np.zeros((3, 3))
    m[:2, :2], m[:2, 2:] = a, b
    e = expm(m * 0.02)
    ad, bd = e[:2, :2], e[:2, 2]
    x = np.zeros(2)
    ref = []
    for k in range(n):
        x = ad @ x + bd * dpa[k]
        ref.append(x[0])
    # RK4 at h = 1 ms on a 6.5 Hz mode: local error ~ (ωh)^5/120 ~ 1e-9 per step; the angles
    # here are ~1e-2 rad, so 1e-6 rad absolute is a safe bound for the accumulated error.
    np.testing.assert_allclose(alpha, ref, atol=1e-6)
    assert np.max(np.abs(ref)) > 5e-3  # the test moved the arm


def _energy(x: np.ndarray, p: np.ndarray, load: float) -> float:
    """Kinetic + elastic + gravity energy; gravity along the packed direction ĝ (V = −G R n·ĝ),
    and the potential −τ·q of the constant bellows torque τ = η C p (zero for equal pressures
    on the paper's placement)."""
    a, b, da, db = x[Ly.X_ALPHA], x[Ly.X_BETA], x[Ly.X_DALPHA], x[Ly.X_DBETA]
    r, dr = x[Ly.X_R], x[Ly.X_DR]
    big_m = p[P.M]
    rad = p[P.R0] + r
    kin = 0.5 * (load + big_m / 4) * rad**2 * (db**2 + math.cos(b) ** 2 * da**2)
    kin += 0.5 * (big_m + load) * dr**2
    pg = x[Ly.X_P : Ly.X_P + 3] - p[P.PATM]
    k = p[P.KM] + p[P.KAPPA] * pg.mean()
    q = p[P.QLIM]
    pot = 0.0
    for th in (a, b):
        pot += 0.5 * k * th**2 + k * p[P.C3] * th**4 / (4 * q**2)
    n = np.array([math.sin(b), -math.cos(b) * math.sin(a), math.cos(b) * math.cos(a)])
    pot -= (big_m / 2 + load) * p[P.G] * rad * float(n @ p[P.GDIR : P.GDIR + 3])
    tau = p[P.ETA] * np.array([p[P.LEV_A : P.LEV_A + 3] @ pg, p[P.LEV_B : P.LEV_B + 3] @ pg])
    pot -= float(tau @ [a, b])
    r_rest = p[P.AX_GAIN] * (pg.min() - p[P.AX_PREF])
    pot += 0.5 * p[P.AX_K] * (r - r_rest) ** 2
    return kin + pot


def energy_drift(extra: list[str], angles: tuple[float, float]) -> tuple[float, SimBackend]:
    """Largest relative change of :func:`_energy` over 5 s with damping off and constant equal
    pressures, from the pose ``angles`` [rad] with a velocity kick; ``extra`` overrides."""
    cfg = load_config(
        overrides=[
            *quiet_overrides(),
            "twin.effects.pneumatics=false",
            "twin.effects.damping=false",
            "twin.effects.viscoelastic=false",
            "twin.effects.flex_mode=false",
            "twin.effects.joint_limits=false",
            "twin.mechanics.axial_zeta=0",
            *extra,
        ]
    )
    sim = SimBackend(cfg)
    sp = np.array([1.1, 1.1, 1.1])
    sim.mount_load(0.2)
    sim.reset(sp, settle_s=0.0)
    sim.x[Ly.X_ALPHA], sim.x[Ly.X_BETA] = angles
    sim.x[Ly.X_DALPHA], sim.x[Ly.X_DBETA], sim.x[Ly.X_DR] = 1.5, -2.0, 0.05
    load = sim.d[Ly.D_LOAD]
    e0 = _energy(sim.x, sim.p, load)
    energies = []
    for _ in range(250):  # 5 s
        sim.step(Command(sp))
        energies.append(_energy(sim.x, sim.p, load))
    return float(np.max(np.abs(np.array(energies) - e0)) / abs(e0)), sim


def test_energy_is_conserved_without_damping() -> None:
    """Spherical mechanics with gravity, cubic stiffening and the axial slide, no damping and
    constant equal pressures: the total energy stays constant (the equations are Lagrangian)."""
    drift, sim = energy_drift([], (0.6, 0.3))
    # RK4 with h = 1 ms: energy error O(h^4) per unit time; relative 1e-6 over 5 s is ~100x
    # the observed drift and far below any modelling error (a missing Coriolis or J̇ term
    # changes the energy by percent).
    assert drift < 1e-6
    assert sim.truth.load_kg == pytest.approx(0.2)  # the mounted load stayed on
    assert abs(sim.x[Ly.X_DALPHA]) + abs(sim.x[Ly.X_DBETA]) > 0.1


def test_joint_limits_stop_the_link() -> None:
    cfg = load_config(
        overrides=[
            *quiet_overrides(),
            "twin.effects.pneumatics=false",
            "twin.effects.stiffness_from_pressure=false",
            "twin.effects.cubic_stiffening=false",
        ]
    )
    sim = SimBackend(cfg)
    sim.reset(np.array([0.0, 0.0, 0.0]), settle_s=0.0)
    # η Δp = 8.5 × 2.5 N·m at the limit against k θ_lim = 13 N·m: ~115° without limits
    sp = np.array(xi(0.0, 2.5, 0.0)).reshape(3)
    for _ in range(150):
        sim.step(Command(sp))
    lim = cfg.twin.mechanics.joint_limit_deg
    assert lim < math.degrees(sim.truth.alpha_rad) < lim + 15


def test_flexible_mode_rings_near_its_frequency() -> None:
    """Free response of the tip relative to the link after a kick: about the configured mode
    (20 Hz unloaded; the two-inertia mode with the joint spring is slightly above)."""
    cfg = load_config(overrides=[*quiet_overrides(), "twin.effects.pneumatics=false"])
    sim = SimBackend(cfg)
    sim.reset(np.array([1.0, 1.0, 1.0]), settle_s=0.0)
    sim.x[Ly.X_DPHI_A] = 0.5
    n = 1000
    log = np.zeros((n, Ly.NL))
    phi = []
    for k in range(n):
        advance(
            sim.x,
            sim.d,
            sim.pid,
            sim.ring,
            sim.rng,
            sim.p,
            sim._gains,
            np.array([1.0, 1.0, 1.0]),
            sim.line,
            0.0,
            1,
            k,
            sim._meas,
            sim._truth,
            log,
            False,
            np.empty(NWORK),
        )
        phi.append(sim.x[Ly.X_PHI_A])
    spec = np.abs(np.fft.rfft(np.array(phi) - np.mean(phi)))
    freqs = np.fft.rfftfreq(n, 1e-3)
    f_peak = freqs[np.argmax(spec)]
    assert 18.0 < f_peak < 24.0


@pytest.mark.parametrize("substeps", [1])
def test_integration_step_is_converged(substeps: int) -> None:
    """RK4 at the default substeps stays within 0.02° (the motion-capture noise) of an
    8-substep reference over 10 s of aggressive setpoint steps (twin.params.substeps)."""
    from softarm.bench import _setpoint_schedule

    res = {}
    for ns in (substeps, 8):
        cfg = load_config(overrides=[*quiet_overrides(), f"twin.substeps={ns}"])
        sim = SimBackend(cfg, seed=3)
        sched = _setpoint_schedule(cfg, 500, 3)
        sim.reset(sched[0], settle_s=0.5)
        out = []
        for k in range(500):
            sim.step(Command(sched[k]))
            out.append([sim.truth.alpha_rad, sim.truth.beta_rad])
        res[ns] = np.degrees(np.array(out))
    assert np.max(np.abs(res[substeps] - res[8])) < 0.02
