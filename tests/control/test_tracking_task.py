"""Tracking task on the FakeBackend (exact linear plant): convergence, accuracy, schedule switch,
invalid frames, finite commands, κ rule."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from tests.control._control_standin import StandInModel

from softarm.backends.base import Measurement
from softarm.backends.fake import FakeBackend
from softarm.control import trajectories as tr
from softarm.control.closed_loop import realised_closed_loop
from softarm.control.tuning import kappa_from_crossover, tuned_config
from softarm.tasks.tracking import TrackingPolicy, run_tracking

DT = 0.02  # the default outer period (timing.outer_rate_hz = 50)

MODEL = StandInModel()


def _fake(mass_kg: float = 0.0, gravity: float = 9.81) -> FakeBackend:
    # The fake plant uses the stand-in's parameters at p̄ = 1.0 bar: the model is exact there.
    return FakeBackend(
        MODEL.axis_params("alpha", 1.0),
        MODEL.axis_params("beta", 1.0),
        load_mass_kg=mass_kg,
        gravity_m_s2=gravity,
    )


def test_kappa_rule_gives_the_same_crossover_on_arm_variants() -> None:
    """κη = ω_c at p̄_nom for any η; the realised loop is stable for stiff/soft/weak variants."""
    for scale_eta, scale_k in [(1.0, 1.0), (0.5, 1.0), (2.0, 1.0), (1.0, 2.0), (1.0, 0.5)]:

        class Variant(StandInModel):
            def axis_params(self, axis, pbar_bar, se=scale_eta, sk=scale_k):  # type: ignore[no-untyped-def]
                p = super().axis_params(axis, pbar_bar)
                return replace(p, eta=p.eta * se, k=p.k * sk)

        v = Variant()
        ka, kb = kappa_from_crossover(v, 5.0, 1.1)
        assert ka * v.axis_params("alpha", 1.1).eta == pytest.approx(5.0, rel=1e-12)
        assert kb * v.axis_params("beta", 1.1).eta == pytest.approx(5.0, rel=1e-12)
        fb = tuned_config(v, 5.0)
        for axis in ("alpha", "beta"):
            for m in (0.0, 0.3):
                assert realised_closed_loop(v, fb, axis, 1.1, m, 1).max_pole_abs() < 1.0


def test_tracking_converges_with_steady_state_accuracy() -> None:
    """After a 60° carry plus 2 s hold the error is below 0.05° (integral action, exact plant)."""
    fb = tuned_config(MODEL, 5.0)
    traj = tr.carry(load_kg=0.2, hold_after_s=3.0, pbar_bar=1.0, dt_s=DT)
    res = run_tracking(_fake(0.2), MODEL, fb, traj, settle_s=0.0)
    for axis in ("alpha", "beta"):
        e = np.degrees(res.error_rad[axis])
        # the slowest closed-loop pole at ω_c = 5 rad/s decays with e^{-5t}; 3 s → < 1e-6 of 20°
        assert np.max(np.abs(e[-10:])) < 0.05
        assert np.max(np.abs(e)) < 40.0  # bounded transient (60° move, 0.6 s)
    assert res.n_invalid == 0 and res.n_nonfinite == 0


def test_mass_schedule_switch_is_stable_and_bumpless() -> None:
    """Schedule 0 → 0.2 → 0 kg while holding a pose on an unloaded plant: no jump, bounded."""
    fb = tuned_config(MODEL, 5.0)
    a = tr.hold(1.0, 10.0, 0.0, 1.0, mass_kg=0.0, mass_end_kg=0.2, dt_s=DT)
    b = tr.hold(1.0, 10.0, 0.0, 1.0, mass_kg=0.2, dt_s=DT)
    c = tr.hold(3.0, 10.0, 0.0, 1.0, mass_kg=0.2, mass_end_kg=0.0, dt_s=DT)
    traj = tr.concatenate([tr.hold(1.0, 10.0, 0.0, 1.0, dt_s=DT), a, b, c])
    res = run_tracking(_fake(0.0), MODEL, fb, traj, settle_s=0.0)
    dp = res.log.info["dp_beta_bar"]
    # the feedforward changes by (0.2 g R0)/η ≈ 0.065 bar over 50 samples (min-jerk peak slope
    # 1.875/50 per sample) → ≤ 2.5 mbar per step; the gain change itself must add no jump.
    assert np.max(np.abs(np.diff(dp))) < 0.01
    # A wrong feedforward of 0.065 bar left uncompensated would move β statically by
    # 0.2·g·R0/k ≈ 3.9°; the integrator must keep the transient well inside that.
    for axis in ("alpha", "beta"):
        e = np.degrees(res.error_rad[axis])
        assert np.max(np.abs(e)) < 2.0
        assert np.max(np.abs(e[-10:])) < 0.1


class _Dropouts:
    """Wraps a backend; every 7th measurement is invalid (NaN), a burst of 5 at step 40."""

    def __init__(self, inner: FakeBackend) -> None:
        self.inner, self.clock, self.n = inner, inner.clock, 0

    def _mask(self, m: Measurement) -> Measurement:
        self.n += 1
        if self.n % 7 == 0 or 40 <= self.n < 45:
            return replace(m, alpha_rad=math.nan, beta_rad=math.nan, valid=False)
        return m

    def reset(self, sp, settle_s=2.0):  # type: ignore[no-untyped-def]
        return self.inner.reset(sp, settle_s)

    def step(self, cmd):  # type: ignore[no-untyped-def]
        return self._mask(self.inner.step(cmd))

    def close(self) -> None:
        pass


def test_invalid_frames_are_counted_and_commands_stay_finite() -> None:
    fb = tuned_config(MODEL, 5.0)
    traj = tr.carry(load_kg=0.0, hold_after_s=2.0, pbar_bar=1.0, dt_s=DT)
    res = run_tracking(_Dropouts(_fake(0.0)), MODEL, fb, traj, settle_s=0.0)
    assert res.n_invalid == int(np.sum(res.log.measured["valid"] < 0.5)) > 5
    assert np.all(np.isfinite(res.log.command["p_sp_bar"]))
    assert np.all(np.isnan(res.error_rad["alpha"][res.log.measured["valid"] < 0.5]))
    e = np.abs(np.degrees(res.error_rad["alpha"][-10:]))
    assert np.nanmax(e) < 0.1  # still converges


def test_integrator_frozen_on_invalid_frame() -> None:
    fb = tuned_config(MODEL, 5.0)
    traj = tr.hold(0.2, 10.0, 0.0, 1.0, dt_s=DT)
    pol = TrackingPolicy(MODEL, fb, traj)
    good = Measurement(0, 0.0, 0, 0.0, 0.0, 0.0, True)
    bad = Measurement(20, 0.02, 1, 0.02, math.nan, math.nan, False)
    pol.command(0, 0.0, good)
    before = pol.state.alpha.integ_bar
    cmd, _ = pol.command(1, 0.02, bad)
    assert pol.state.alpha.integ_bar == before
    assert np.all(np.isfinite(cmd.p_sp_bar)) and pol.n_invalid == 1


def test_correction_is_added_to_the_reference_not_the_feedforward() -> None:
    fb = tuned_config(MODEL, 5.0)
    traj = tr.hold(0.2, 0.0, 0.0, 1.0, dt_s=DT)
    n = traj.n_samples
    corr = {"alpha": np.full(n, 0.01), "beta": np.full(n, -0.02)}
    pol = TrackingPolicy(MODEL, fb, traj, correction=corr)
    _, info = pol.command(0, 0.0, Measurement(0, 0.0, 0, 0.0, 0.0, 0.0, True))
    assert info["ref_alpha_rad"] == pytest.approx(0.01)
    assert info["ref_beta_rad"] == pytest.approx(-0.02)
    assert info["sp_beta_rad"] == 0.0
    with pytest.raises(ValueError, match="correction"):
        TrackingPolicy(MODEL, fb, traj, correction={"alpha": np.zeros(n + 1)})


def test_the_policy_logs_a_setpoint_the_clip_cut() -> None:
    """Within the limit the command passes as computed (``clamped`` 0); with the limit below
    the hold's setpoints (p̄ = 1 bar) the clip cuts them to it and the log says so."""
    fb = tuned_config(MODEL, 5.0)
    traj = tr.hold(0.2, 10.0, 0.0, 1.0, dt_s=DT)
    meas = Measurement(0, 0.0, 0, 0.0, 0.0, 0.0, True)
    cmd, info = TrackingPolicy(MODEL, fb, traj, p_max_bar=3.0).command(0, 0.0, meas)
    assert info["clamped"] == 0.0 and 0.0 < np.max(cmd.p_sp_bar) < 3.0
    cmd, info = TrackingPolicy(MODEL, fb, traj, p_max_bar=0.5).command(0, 0.0, meas)
    assert info["clamped"] == 1.0 and np.max(cmd.p_sp_bar) == 0.5
