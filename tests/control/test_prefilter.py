"""Reference prefilter: the low-order inverse of the nominal closed loop (issue #16)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.config import StackConfig
from softarm.control.closed_loop import realised_closed_loop
from softarm.control.feedback import FeedbackConfig
from softarm.control.prefilter import inverse_coefficients, prefilter_offset, prefilter_offsets
from softarm.control.trajectories import Trajectory
from softarm.control.tuning import kappa_from_crossover
from softarm.tasks.learning import lifted_reference

MODEL = StandInModel()
DT = 0.02


def _fb(w: float, **kw: object) -> FeedbackConfig:
    ka, kb = kappa_from_crossover(MODEL, w)
    return replace(FeedbackConfig(dp_limit_bar=1.5), kappa_alpha=ka, kappa_beta=kb, **kw)


def _carry() -> np.ndarray:
    """The loaded carry's shape: 60° minimum jerk in 0.6 s after 0.12 s, 2.12 s window."""
    t = np.arange(0.0, 2.12, DT)
    s = np.clip((t - 0.12) / 0.6, 0.0, 1.0)
    return np.radians(60.0) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def _simulate(fb: FeedbackConfig, r: np.ndarray, delay: int) -> np.ndarray:
    """Angle of the realised linear loop (nominal p̄, m = 0, ``delay`` samples) driven by r."""
    cl = realised_closed_loop(MODEL, fb, "alpha", None, 0.0, delay)
    z, y = np.zeros(cl.A.shape[0]), np.empty(r.size)
    for k, rk in enumerate(r):
        y[k] = float(cl.C[0] @ z)
        z = cl.A @ z + cl.B[:, 0] * rk
    return y


@pytest.mark.parametrize("w", [5.0, 10.0, 18.0])
def test_first_coefficient_is_the_inverse_velocity_constant(w: float) -> None:
    # The cancelling loop is type 1 with K_v = κη = ω_c at p̄_nom: c_1 = 1/K_v exactly; the
    # fit's error is the O(ω⁵) remainder on (0, 0.2 ω_c], ~1e-7 relative.
    c = inverse_coefficients(MODEL, _fb(w, prefilter="inverse"), "alpha")
    assert c[0] == pytest.approx(1.0 / w, rel=1e-5)
    assert c[1] > 0.0  # the lag, roll-off and hold add to the second-order term


@pytest.mark.parametrize("w", [10.0, 18.0])
def test_prefilter_removes_the_velocity_lag_on_the_nominal_loop(w: float) -> None:
    sp = _carry()
    fb = _fb(w, prefilter="inverse")
    e_fb = np.abs(np.degrees(sp - _simulate(fb, sp, 0))).max()
    e_pf = np.abs(np.degrees(sp - _simulate(fb, sp + prefilter_offset(MODEL, fb, sp, "alpha"), 0)))
    # without: the lag ≈ peak rate / ω_c (187°/s ÷ ω_c); with: the O(s⁴) truncation only
    assert e_fb > 0.8 * np.degrees(np.radians(60.0) * 1.875 / 0.6) / w
    assert e_pf.max() < e_fb / 100.0


def test_outside_delay_is_inverted_too() -> None:
    # one whole sample of measurement delay in the loop: the prefilter told about it (θ = dt)
    # keeps the residual at the delay-free level; one told nothing leaves the c_1·θ·r̈ term
    sp, base = _carry(), _fb(10.0, prefilter="inverse")
    told = replace(base, measurement_delay_s=DT)

    def err(fb: FeedbackConfig, r: np.ndarray) -> float:
        return float(np.abs(np.degrees(sp - _simulate(fb, r, 1))).max())

    e_fb = err(base, sp)
    e_told = err(told, sp + prefilter_offset(MODEL, told, sp, "alpha"))
    e_not = err(base, sp + prefilter_offset(MODEL, base, sp, "alpha"))
    assert e_told < 0.2 * e_not
    assert e_told < e_fb / 100.0


def test_off_gives_zero_offset_and_a_hold_has_none() -> None:
    sp = _carry()
    assert not np.any(prefilter_offset(MODEL, _fb(10.0), sp, "alpha"))
    pa, pb = prefilter_offsets(MODEL, _fb(10.0, prefilter="inverse"), sp, np.zeros_like(sp))
    assert not np.any(pb)  # a constant set point needs no prefilter
    assert abs(pa[0]) < 1e-12 and abs(pa[-1]) < 1e-12  # at rest before and after the move
    assert np.degrees(pa.max()) > 10.0  # ≈ the lag it removes


def test_lifted_reference_input_includes_the_prefilter_output_does_not() -> None:
    sp = _carry()
    n = sp.size
    traj = Trajectory(DT, sp, np.zeros(n), np.full(n, 1.1), np.zeros(n))
    fb = _fb(10.0, prefilter="inverse")
    out0, in0 = lifted_reference(traj, "alpha")
    out1, in1 = lifted_reference(traj, "alpha", MODEL, fb)
    np.testing.assert_array_equal(out0, out1)
    np.testing.assert_allclose(in1 - in0, prefilter_offset(MODEL, fb, sp, "alpha"), atol=1e-15)


def test_bad_prefilter_names_the_field() -> None:
    with pytest.raises(ValueError, match="prefilter"):
        FeedbackConfig(prefilter="lead")
    with pytest.raises(ValueError, match="measurement_delay_s"):
        FeedbackConfig(measurement_delay_s=-0.1)
    with pytest.raises(ValueError, match="reference_prefilter"):
        StackConfig.model_validate({"control": {"reference_prefilter": "lead"}})


def test_policy_gives_the_loop_the_prefiltered_reference_and_logs_the_set_point() -> None:
    from softarm.backends.base import Measurement
    from softarm.tasks.tracking import TrackingPolicy

    sp = _carry()
    n = sp.size
    traj = Trajectory(DT, sp, np.zeros(n), np.full(n, 1.1), np.zeros(n))
    fb = _fb(10.0, prefilter="inverse")
    corr = {"alpha": np.full(n, 1e-3)}
    policy = TrackingPolicy(MODEL, fb, traj, corr)
    off = prefilter_offset(MODEL, fb, sp, "alpha")
    k = int(np.argmax(off))
    info: dict[str, float] = {}
    for step in range(k + 1):
        meas = Measurement(
            step * 20, step * DT, step, step * DT, float(sp[step]), 0.0, True, np.zeros(3)
        )
        _, info = policy.command(step, step * DT, meas)
    assert info["sp_alpha_rad"] == sp[k]  # errors are scored against the planned set point
    assert info["ref_alpha_rad"] == pytest.approx(sp[k] + off[k] + 1e-3, abs=1e-12)
