"""The valves' minimum-time bound of a rest-to-rest move (softarm.control.min_time).

The model is the twin's identified default at p̄ = 1.0 bar (η 7.98 N·m/bar, T 3.1 ms, d 0.135
N·m·s/rad, k 8.96 N·m/rad, M 0.2 kg, R0 0.3479 m); limits are the configuration's defaults (fill
8, vent 4 bar/s, 3.0 bar, |Δp| 1.5 bar).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from scipy.optimize import lsq_linear

from softarm.allocation import BellowsGeometry
from softarm.arm_spec import gravity_direction
from softarm.control.min_time import FEAS_TOL, MoveBound, ValveLimits, move_bound
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

ETA, T_LAG, D, K = 7.978, 3.146e-3, 0.1346, 8.956
LIMITS = ValveLimits(fill_rate_bar_s=8.0, vent_rate_bar_s=4.0, max_pressure_bar=3.0,
                     dp_limit_bar=1.5)  # fmt: skip
C_ALPHA = BellowsGeometry().levers[0]


def _model() -> LPVModel:
    ax = AxisModel(*(ParamPolynomial((v,)) for v in (ETA, T_LAG, D, K)))
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)


MODEL = _model()


def _bound(
    mass: float = 0.2, lim: ValveLimits = LIMITS, dt: float = 2e-3, **kw: float
) -> MoveBound:
    args = {"start_deg": -30.0, "end_deg": 30.0, "pbar_bar": 1.0, "mass_kg": mass, **kw}
    return move_bound(MODEL, lim, axis="alpha", dt_s=dt, **args)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def carry() -> MoveBound:
    return _bound()


def _augmented(mass: float) -> tuple[np.ndarray, np.ndarray]:
    """(θ, θ̇, τ, Δp) with input Δṗ: the model's ODE written out independently."""
    j = (mass + 0.2 / 4) * 0.3479**2
    f = np.array([[0, 1, 0, 0], [-K / j, -D / j, 1 / j, 0], [0, 0, -1 / T_LAG, ETA / T_LAG],
                  [0, 0, 0, 0]], dtype=float)  # fmt: skip
    return f, np.array([0.0, 0.0, 0.0, 1.0])


def test_the_bound_is_attained_by_its_pressures_in_continuous_time(carry: MoveBound) -> None:
    # The LP's pressure trajectory, linear between samples, integrated by an adaptive ODE solver
    # on the model's equations: it must respect every valve limit and end at rest at +30°.
    p, dt = carry.pressures_bar, carry.dt_s
    rate = np.diff(p, axis=0) / dt
    tol = 2 * FEAS_TOL  # the LP solver's feasibility tolerance
    assert rate.max() <= LIMITS.fill_rate_bar_s + tol / dt
    assert rate.min() >= -LIMITS.vent_rate_bar_s - tol / dt
    assert p.min() >= 1.0 - tol and p.max() <= LIMITS.max_pressure_bar + tol
    u = p @ C_ALPHA
    assert np.abs(u).max() <= LIMITS.dp_limit_bar + tol
    f, _ = _augmented(0.2)
    t = np.arange(p.shape[0]) * dt
    th0 = math.radians(-30)

    def rhs(tt: float, x: np.ndarray) -> np.ndarray:
        z = np.append(x, np.interp(tt, t, u))
        return (f @ z)[:3]

    sol = solve_ivp(rhs, (0.0, t[-1]), [th0, 0.0, K * th0], rtol=1e-10, atol=1e-12,
                    max_step=dt / 4)  # fmt: skip
    th, om, tau = sol.y[:, -1]
    assert math.degrees(th) == pytest.approx(30.0, abs=0.02)
    assert abs(math.degrees(om)) < 2.0  # deg/s; a 0.1 s rest-to-rest move peaks near 1000 deg/s
    assert tau == pytest.approx(K * math.radians(30), abs=0.01)
    assert u[-1] == pytest.approx(K * math.radians(30) / ETA, abs=1e-6)


def _brute_force_residual(horizon_s: float, mass: float, segments: int = 300) -> float:
    """Least terminal miss of any Δṗ in [−ρ, ρ], piecewise constant on ``segments`` steps.

    Δṗ_α = Σ_X c_X ṗ_X with ṗ_X in [−r_v, r_f] lies in [−ρ, ρ], ρ = Σ_{c>0} c r_f + Σ_{c<0} |c| r_v
    (= √3/2 (r_f + r_v) for the paper's placement), whatever the pressures: without the pressure
    and Δp limits this is a superset of the valves' inputs, so a miss > 0 at a horizon means no
    valve input reaches rest by then. The terminal
    state is linear in the controls and the box is convex: bounded least squares finds the
    global minimum.
    """
    f, g = _augmented(mass)
    c = C_ALPHA
    rho = float(c[c > 0].sum() * LIMITS.fill_rate_bar_s - c[c < 0].sum() * LIMITS.vent_rate_bar_s)
    h = horizon_s / segments
    e = sla.expm(np.block([[f, g[:, None]], [np.zeros((1, 5))]]) * h)
    phi, gam = e[:4, :4], e[:4, 4]
    th0, th1 = math.radians(-30), math.radians(30)
    z0 = np.array([th0, 0.0, K * th0, K * th0 / ETA])
    z1 = np.array([th1, 0.0, K * th1, K * th1 / ETA])
    cols, free = [], z0.copy()
    powers = [np.eye(4)]
    for _ in range(segments):
        powers.append(phi @ powers[-1])
        free = phi @ free
    cols = [powers[segments - 1 - i] @ gam for i in range(segments)]
    scale = np.array([1.0, 0.05, 1.0 / K, 1.0])  # rad, rad/s ~ rad/(20 s), N·m → rad, bar
    a = np.array(cols).T * scale[:, None]
    res = lsq_linear(a, (z1 - free) * scale, bounds=(-rho, rho), tol=1e-12)
    return float(np.linalg.norm(a @ res.x - (z1 - free) * scale))


def test_brute_force_cannot_beat_the_bound(carry: MoveBound) -> None:
    # Independent: a superset of inputs, its own discretisation (0.8 ms) and solver. One LP
    # sample (2 ms) below the bound nothing reaches rest (measured miss 7e-3), one above
    # something does (4e-14): the bound is the continuous optimum to within a sample.
    miss_below = _brute_force_residual(carry.time_s - carry.dt_s, 0.2)
    miss_above = _brute_force_residual(carry.time_s + carry.dt_s, 0.2)
    assert miss_above < 1e-6
    assert miss_below > 1e-3  # rad-scaled: 0.06° or its equivalent in rate, torque or Δp


def test_bound_is_dt_converged_and_monotone(carry: MoveBound) -> None:
    assert carry.time_s == pytest.approx(0.232, abs=0.004)  # the identified twin: 0.232 s
    assert abs(_bound(dt=1e-3).time_s - carry.time_s) <= 0.002
    assert _bound(mass=0.0).time_s < carry.time_s  # the load's inertia costs time
    fast = ValveLimits(16.0, 8.0, 3.0, 1.5)
    assert _bound(lim=fast).time_s < carry.time_s  # faster valves, shorter move
    # lower bound by the pressure alone: Δp must travel u1 − u0 at ≤ Σ|c_X| max(r) bar/s
    du = 2 * K * math.radians(30) / ETA
    assert carry.time_s >= du / (np.abs(C_ALPHA).sum() * 8.0)


def test_no_move_takes_no_time() -> None:
    assert _bound(start_deg=10.0, end_deg=10.0).time_s == 0.0


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"pbar_bar": 1.5}, "pbar_bar"),
        ({"mass_kg": -0.1}, "mass_kg"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"end_deg": float("nan")}, "end_deg"),
        ({"end_deg": 85.0}, "end_deg: holding it needs"),
        ({"axis": "gamma"}, "axis"),
        ({"gravity_dir": gravity_direction("lying")}, "gravity loads alpha"),
    ],
)
def test_bad_input_is_refused_naming_it(kw: dict, match: str) -> None:
    args = {"axis": "alpha", "start_deg": -30.0, "end_deg": 30.0, "pbar_bar": 1.0,
            "mass_kg": 0.2, "dt_s": 2e-3, **kw}  # fmt: skip
    with pytest.raises(ValueError, match=match):
        move_bound(MODEL, LIMITS, **args)


@pytest.mark.parametrize("field", ["fill_rate_bar_s", "vent_rate_bar_s", "dp_limit_bar"])
def test_valve_limits_must_be_positive(field: str) -> None:
    vals = {"fill_rate_bar_s": 8.0, "vent_rate_bar_s": 4.0, "max_pressure_bar": 3.0,
            "dp_limit_bar": 1.5, field: 0.0}  # fmt: skip
    with pytest.raises(ValueError, match=f"ValveLimits.{field}"):
        ValveLimits(**vals)
