"""Gain-scheduled feedback: discretisation, scheduling, bumpless transfer, anti-windup."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _control_standin import AxisPlant, StandInModel

from softarm.control.feedback import (
    FeedbackConfig,
    FeedbackController,
    controller_matrices,
    scheduled_gains,
)

MODEL = StandInModel()
CFG = FeedbackConfig()


def _c_discrete(gains, cfg: FeedbackConfig, w: np.ndarray) -> np.ndarray:
    A, B, C, D = controller_matrices(gains, cfg)
    z = np.exp(1j * w * cfg.dt_s)
    return np.array([(C @ np.linalg.solve(zi * np.eye(3) - A, B) + D)[0, 0] for zi in z])


def _c_continuous(gains, s: np.ndarray, tau: float | None) -> np.ndarray:
    c = gains.kd * s + gains.kp + gains.ki / s
    return c if tau is None else c / (tau * s + 1.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("kappa_alpha", 0.0),
        ("kappa_beta", -1.0),
        ("kappa_alpha", math.nan),
        ("tau_f_s", 0.005),  # below dt/2
        ("tau_f_s", 2.0),
        ("dp_limit_bar", 0.0),
        ("dp_limit_bar", 11.0),
        ("dt_s", 0.0),
    ],
)
def test_config_rejects_out_of_range_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field) as err:
        FeedbackConfig(**{field: value})
    assert "must be in" in str(err.value)


@pytest.mark.parametrize("mass", [0.0, 0.3])
def test_discrete_controller_is_exact_tustin_of_rolled_off_pid(mass: float) -> None:
    # Tustin maps C_f(s) to C_f((2/dt)(z-1)/(z+1)): on the unit circle C_d(e^{jw dt}) equals
    # C_f(j w_w) with w_w = (2/dt) tan(w dt/2) exactly, so only rounding error is allowed.
    g = scheduled_gains(MODEL, CFG, "alpha", 1.1, mass)
    w = np.linspace(0.1, 150.0, 200)
    ww = 2.0 / CFG.dt_s * np.tan(w * CFG.dt_s / 2.0)
    cd = _c_discrete(g, CFG, w)
    cf = _c_continuous(g, 1j * ww, CFG.tau_f_s)
    np.testing.assert_allclose(cd, cf, rtol=1e-9)


@pytest.mark.parametrize("mass", [0.0, 0.3])
def test_discrete_controller_matches_paper_pid_at_low_frequency(mass: float) -> None:
    # Relative error against the improper C(jw) = κ(J(jw)² + d jw + k)/(jw):
    #   roll-off: |1/(1 + jwτ) − 1| = wτ/√(1 + (wτ)²);
    #   warping: C_d = C_f(j w_w), (w_w − w)/w = tan(x)/x − 1 (x = w dt/2), times |d ln C_f/d ln w|,
    #   which is ≤ 1 (integrator) + 2·w/|jw − z| (the zeros, ≥ 13 rad/s away from jw for w ≤ 5)
    #   + wτ (filter pole) < 1.9.
    # Tolerance: the sum with 10 % slack for the second-order cross terms.
    g = scheduled_gains(MODEL, CFG, "beta", 1.0, mass)
    w = np.linspace(0.01, 5.0, 100)
    x = w * CFG.dt_s / 2.0
    tau = CFG.tau_f_s
    bound = 1.1 * (w * tau / np.sqrt(1 + (w * tau) ** 2) + 1.9 * (np.tan(x) / x - 1.0))
    rel = np.abs(_c_discrete(g, CFG, w) / _c_continuous(g, 1j * w, None) - 1.0)
    assert np.all(rel <= bound)
    assert rel[-1] > 0.5 * bound[-1]  # the bound is not vacuous: the roll-off error dominates


def test_step_equals_state_space_matrices_when_unsaturated() -> None:
    ctrl = FeedbackController(MODEL, FeedbackConfig(dp_limit_bar=10.0))
    rng = np.random.default_rng(1)
    ref = rng.normal(0.0, 0.05, (60, 2))
    meas = rng.normal(0.0, 0.05, (60, 2))
    state = ctrl.initial_state()
    mats = [controller_matrices(ctrl.gains(ax, 1.1, 0.2), ctrl.config) for ax in ("alpha", "beta")]
    c = [np.zeros(3), np.zeros(3)]
    for k in range(60):
        state, dp, info = ctrl.step(state, tuple(ref[k]), tuple(meas[k]), 1.1, 0.2)
        assert not any(info.saturated)
        for n, (A, B, C, D) in enumerate(mats):
            e = ref[k, n] - meas[k, n]
            u = float(C[0] @ c[n] + D[0, 0] * e)
            c[n] = A @ c[n] + B[:, 0] * e
            assert dp[n] == pytest.approx(u, rel=1e-12, abs=1e-14)


def _settle_at_pose(ctrl: FeedbackController, theta_ref: float, pbar: float, mass: float):
    """Run the α loop on the stand-in plant until steady state; return the controller state."""
    plant = AxisPlant(MODEL.axis_params("alpha", pbar), MODEL.inertia(mass))
    state = ctrl.initial_state()
    y = 0.0
    for _ in range(800):
        state, dp, _ = ctrl.step(state, (theta_ref, 0.0), (y, 0.0), pbar, mass)
        y = plant.step(dp[0])
    return state


@pytest.mark.parametrize(("pbar2", "mass2"), [(1.2, 0.0), (1.0, 0.3), (1.2, 0.3)])
def test_gain_change_at_zero_error_is_bumpless(pbar2: float, mass2: float) -> None:
    ctrl = FeedbackController(MODEL)
    state = _settle_at_pose(ctrl, 0.4, 1.0, 0.0)
    assert state.alpha.integ_bar == pytest.approx(MODEL.axis_params("alpha", 1.0).k * 0.4 / 10.0)
    # Two steps of exactly zero error flush the filter (a = 0 for τ_f = dt/2: a 2-tap average).
    for _ in range(2):
        state, dp0, _ = ctrl.step(state, (0.4, 0.0), (0.4, 0.0), 1.0, 0.0)
    state, dp1, info = ctrl.step(state, (0.4, 0.0), (0.4, 0.0), pbar2, mass2)
    g0, g1 = ctrl.gains("alpha", 1.0, 0.0), info.gains[0]
    # The gains really changed (a gain-times-∫e integrator would jump by ki1/ki0 − 1 or more) ...
    assert max(abs(g1.ki / g0.ki - 1), abs(g1.kd / g0.kd - 1)) > 0.15
    assert dp1 == dp0  # ... and the output did not move at all (machine precision).


def _windup_run(anti_windup: bool, mass: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # Limit 0.5 bar can hold at most η·0.5/k = 0.5 rad; the reference 1.0 rad keeps the output
    # saturated for 5 s, then drops to a reachable 0.2 rad.
    cfg = FeedbackConfig(dp_limit_bar=0.5, anti_windup=anti_windup)
    ctrl = FeedbackController(MODEL, cfg)
    plant = AxisPlant(MODEL.axis_params("alpha", 1.0), MODEL.inertia(mass))
    state, y = ctrl.initial_state(), 0.0
    ys, integs, dps = [], [], []
    for k in range(500):
        r = 1.0 if k < 250 else 0.2
        state, dp, info = ctrl.step(state, (r, 0.0), (y, 0.0), 1.0, mass)
        y = plant.step(dp[0])
        ys.append(y)
        integs.append(info.integ_bar[0])
        dps.append(dp[0])
    return np.array(ys), np.array(integs), np.array(dps)


def _recovery_time(ys: np.ndarray) -> float:
    """Time after the reference drop until |θ − 0.2| ≤ 0.01 rad for good [s] (5.0: never)."""
    outside = np.nonzero(np.abs(ys[250:] - 0.2) > 0.01)[0]
    return 0.0 if outside.size == 0 else (outside[-1] + 1) * 0.02


@pytest.mark.parametrize("mass", [0.0, 0.2])
def test_anti_windup_bounds_integrator_and_recovery(mass: float) -> None:
    ys, integs, dps = _windup_run(anti_windup=True, mass=mass)
    assert np.all(np.abs(dps) <= 0.5)
    assert np.all(np.abs(integs) <= 0.5 + 1e-12)  # never beyond what the valve can deliver
    # Recovery bound: the nominal 2 % settling ≈ 4/13.8 rad/s ≈ 0.3 s (+0.1 s margin), plus the
    # decay of the plant resonance excited while saturated. The controller only cancels that
    # mode, it does not damp it: it decays at the open-loop rate σ = d/(2J), from at most the
    # 0.3 rad drop to the 0.01 rad band: ln(30)/σ.
    sigma = MODEL.axis_params("alpha", 1.0).d / (2.0 * MODEL.inertia(mass))
    bound = 0.4 + math.log(0.3 / 0.01) / sigma
    assert _recovery_time(ys) <= bound
    ys_w, integs_w, _ = _windup_run(anti_windup=False, mass=mass)
    assert np.max(integs_w) > 10.0  # without it the integrator winds up (κk·∫e ≈ 10·0.5·5 bar)
    assert _recovery_time(ys_w) > bound + 1.0  # ... and recovery takes much longer


def test_rejects_nonfinite_inputs_and_negative_mass() -> None:
    ctrl = FeedbackController(MODEL)
    s = ctrl.initial_state()
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.step(s, (math.nan, 0.0), (0.0, 0.0), 1.0, 0.0)
    with pytest.raises(ValueError, match="mass_kg"):
        ctrl.step(s, (0.0, 0.0), (0.0, 0.0), 1.0, -0.1)


def test_pbar_is_clipped_to_the_identified_range_for_scheduling() -> None:
    ctrl = FeedbackController(MODEL)
    _, _, info = ctrl.step(ctrl.initial_state(), (0.1, 0.0), (0.0, 0.0), 1.5, 0.0)
    assert info.pbar_sched_bar == 1.2
    assert info.gains[0] == ctrl.gains("alpha", 1.2, 0.0)


def test_initial_state_with_error_has_no_derivative_kick() -> None:
    ctrl = FeedbackController(MODEL)
    e = 0.1
    _, dp, _ = ctrl.step(ctrl.initial_state(error_rad=(e, 0.0)), (e, 0.0), (0.0, 0.0), 1.0, 0.0)
    g = ctrl.gains("alpha", 1.0, 0.0)
    # filter already at e, derivative (e − x)/τ = 0: output is P·e plus one trapezoid of I·e
    assert dp[0] == pytest.approx(g.kp * e + g.ki * e * CFG.dt_s, rel=1e-12)
