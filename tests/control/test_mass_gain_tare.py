"""Per-trial gain tare of the mass estimator: the α balance measures the trial's actuation gain.

Static balances on the stand-in model (no dynamics: the arm at rest at the lifted pick pose), the
true torques those of the model plus a model error B per axis, the α one changing with the load
(as the twin's does, 0.68 N·m/kg), and the measured pressures those of an actuation gain e
(η_true = e η): η Δp_meas = τ/e. The calibration is taken at e = 1 (its mean gain), as the stage
does from many pairs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.allocation import xi
from softarm.control.mass_estimator import MassEstimator, MassEstimatorConfig, calibration

MODEL = StandInModel()
PBAR = 1.1
PRIOR = (0.05, 0.35)
POSE = (math.radians(-30.0), math.radians(1.5))  # the lifted pick pose (α, β) [rad]
B_ALPHA, S_ALPHA, B_BETA = -1.9, 0.68, 0.03  # model errors [N·m], α's load coupling [N·m/kg]
CAL_LOAD = 0.2


def _pressures(mass: float, gain: float) -> np.ndarray:
    """Measured bellows pressures [bar] holding ``mass`` at POSE with actuation gain ``gain``."""
    a, b = POSE
    pa, pb = MODEL.axis_params("alpha", PBAR), MODEL.axis_params("beta", PBAR)
    g, R0, M = MODEL.gravity_m_s2, MODEL.radius_m, MODEL.link_mass_kg
    tau_a = pa.k * a + B_ALPHA + S_ALPHA * mass
    tau_b = pb.k * b + (M / 2 + mass) * g * R0 * math.cos(b) + B_BETA
    return np.array(xi(PBAR, tau_a / (gain * pa.eta), tau_b / (gain * pb.eta)), float).reshape(3)


def _hold(est: MassEstimator, mass: float, gain: float, n: int) -> tuple[float, float, float]:
    """Mean (z_β, φ_β, z_α) of ``n`` static samples (the calibration's hold regression)."""
    zs = [est.regressors(POSE, _pressures(mass, gain), PBAR) for _ in range(n)]
    return tuple(float(np.mean([z[i][j] for z in zs])) for i, j in ((0, 1), (1, 1), (0, 0)))


def _calibrated() -> MassEstimatorConfig:
    """(c, b) and the α balance (b_α, s_α) from holds at e = 1, without and with the load."""
    holds = []
    for m in (0.0, CAL_LOAD):
        est = MassEstimator(MODEL, MassEstimatorConfig(holdoff_s=0.0), (0.0, 1.0))
        est.on_seal()
        holds.append(_hold(est, m, 1.0, 50))
    (z0, phi, za0), (z1, _, za1) = holds
    c, b = calibration(z0, z1, phi, CAL_LOAD)
    return MassEstimatorConfig(
        gain=c,
        bias_nm=b,
        alpha_biases_nm=(za0,),
        alpha_slopes_nm_kg=((za1 - za0) / CAL_LOAD,),
    )


def _trial(cfg: MassEstimatorConfig, mass: float, gain: float) -> MassEstimator:
    """0.5 s unloaded at POSE, the seal, 1 s with ``mass``, all with actuation gain ``gain``."""
    est = MassEstimator(MODEL, cfg, PRIOR)
    for _ in range(25):
        est.update(POSE, _pressures(0.0, gain), PBAR)
    est.on_seal()
    for _ in range(50):
        est.update(POSE, _pressures(mass, gain), PBAR)
    return est


def test_calibration_measures_the_alpha_balance_and_its_load_coupling() -> None:
    cfg = _calibrated()
    assert cfg.alpha_biases_nm[0] == pytest.approx(B_ALPHA, abs=1e-9)
    assert cfg.alpha_slopes_nm_kg[0] == pytest.approx(S_ALPHA, abs=1e-7)


@pytest.mark.parametrize("mass", [0.05, 0.125, 0.35])
@pytest.mark.parametrize("gain", [0.96, 1.04])  # ±2σ of the twin's 2 % drift
def test_tare_removes_the_trials_gain_drift(mass: float, gain: float) -> None:
    cfg = _calibrated()
    untared = _trial(
        dataclasses.replace(cfg, alpha_biases_nm=(), alpha_slopes_nm_kg=()), mass, gain
    )
    tared = _trial(cfg, mass, gain)
    # z_α − b_α(m) = (1 − e) η Δp_α on a static balance (η Δp_meas = τ/e); the filter still
    # remembers the transition window, where s (here 1) is taken as 1/2: its share is at most
    # s_α m /(2 |η Δp_α|) ≈ 4·10⁻³ at 0.35 kg, times the window's weight left in F (< 1/4)
    assert tared.gain_tare == pytest.approx(1.0 - gain, abs=1e-3)
    assert untared.gain_tare == 0.0
    # the filter's own state (the posterior clips to the prior), against the same trial at
    # e = 1 (which keeps the transition window's own bias, under 1 %). Without the tare z_β
    # carries τ_β (1/e − 1), the link's weight too, so m̂ − m = τ_β (1/e − 1)/(c g R0 cos β):
    # about 3 (1 − e) m at 0.125 kg (the campaign's slope); with it, the drift is gone up to
    # the window's share in the α balance (bound above) times η_β Δp_β/(c g R0): < 1 g
    ref = _trial(cfg, mass, 1.0).m
    assert abs(tared.m - ref) <= 1e-3
    predicted = (1.0 / gain - 1.0) * _beta_torque(mass) / (cfg.gain * _phi_beta())
    assert untared.m - ref == pytest.approx(predicted, rel=0.05)
    assert abs(untared.m - ref) > 10 * abs(tared.m - ref)


def _beta_torque(mass: float) -> float:
    """The true β torque τ_β at POSE with ``mass`` [N·m] (η Δp_meas e)."""
    b = POSE[1]
    g, R0, M = MODEL.gravity_m_s2, MODEL.radius_m, MODEL.link_mass_kg
    return MODEL.axis_params("beta", PBAR).k * b + (M / 2 + mass) * g * R0 * math.cos(b) + B_BETA


def _phi_beta() -> float:
    """The uncalibrated static β regressor g R0 cos β [N·m/kg]."""
    return MODEL.gravity_m_s2 * MODEL.radius_m * math.cos(POSE[1])


def test_tare_needs_one_alpha_balance_per_level() -> None:
    with pytest.raises(ValueError, match="alpha_biases_nm and alpha_slopes_nm_kg"):
        MassEstimatorConfig(
            pbar_levels_bar=(1.0, 1.2),
            gains=(0.8, 0.8),
            biases_nm=(0.0, 0.0),
            alpha_biases_nm=(-1.9,),
            alpha_slopes_nm_kg=(0.7,),
        )


def test_policy_gets_the_tare_only_from_a_calibration_with_the_alpha_balance() -> None:
    from softarm.tasks.policy_factory import _levels

    old = {"pbar_bar": [1.0, 1.2], "gains": [0.8, 0.78], "biases_nm": [0.03, 0.01]}
    new = {**old, "alpha_biases_nm": [-1.99, -1.98], "alpha_slopes_nm_kg": [0.68, 0.64]}
    assert "alpha_biases_nm" not in _levels(old, True)  # a calibration stored before: no tare
    assert "alpha_biases_nm" not in _levels(new, False)  # mass_estimation.gain_tare off
    lv = _levels(new, True)
    assert lv["alpha_biases_nm"] == (-1.99, -1.98)
    assert lv["alpha_slopes_nm_kg"] == (0.68, 0.64)
    assert MassEstimatorConfig(**lv).alpha_balance_at(1.1) == pytest.approx((-1.985, 0.66))


def test_tare_is_withheld_where_the_alpha_balance_cannot_measure_the_gain() -> None:
    """A pick pose where the α balance is near zero (k α + B_α ≈ 0) makes the tare's
    denominator vanish: there its standard error exceeds the calibration's target, the tare is
    not applied and the estimate stays that of the untared estimator (which, at 2 % gain drift,
    errs by ≈ 3 (1 − e) m, module docstring); at the default pick it is applied from the first
    update, so the guard changes nothing there."""
    global POSE
    saved = POSE
    rng = np.random.default_rng(3)
    pa = MODEL.axis_params("alpha", PBAR)
    try:
        for alpha, applied in ((math.radians(-30.0), True), (-B_ALPHA / pa.k, False)):
            POSE = (alpha, saved[1])
            cfg = _calibrated()
            est = MassEstimator(MODEL, cfg, PRIOR)
            for _ in range(25):
                est.update(POSE, _pressures(0.0, 1.02) + rng.normal(0, 0.002, 3), PBAR)
            est.on_seal()
            stderrs = []
            for _ in range(50):
                est.update(POSE, _pressures(0.125, 1.02) + rng.normal(0, 0.002, 3), PBAR)
                stderrs.append(est.tare_stderr())
            post = [s for s in stderrs if math.isfinite(s)]
            if applied:
                assert max(post) <= cfg.tare_stderr_max
                assert est.gain_tare != 0.0
                assert est.m == pytest.approx(0.125, abs=0.005)
            else:
                assert min(post) > cfg.tare_stderr_max
                assert est.gain_tare == 0.0
                # bounded: the untared error, 3 (1 − e) m ≈ 7.5 g, not a blown-up tare
                assert abs(est.m - 0.125) < 0.015
    finally:
        POSE = saved
