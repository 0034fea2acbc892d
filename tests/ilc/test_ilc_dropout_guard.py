"""A lost frame's transient is not learned: the fixed guard and the predicted-kick guard
(:mod:`softarm.ilc.dropout`), in the driver and the learn step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from ilc_cases import DT, N, serial_output

from softarm.ilc import (
    AxisProblem,
    DriverConfig,
    ILCWeights,
    LearningDriver,
    NormOptimalILC,
    TrialOutcome,
    certify,
    closed_loop_example,
    lifted_matrix,
    markov_parameters,
    output_window,
)
from softarm.ilc.driver import dropout_guard
from softarm.ilc.dropout import (
    KickModel,
    error_level,
    kick_guard,
    lost_frame_input,
    lost_frame_inputs,
    predicted_kick,
)
from softarm.ilc.lifted import settling_samples

J0 = 60  # the lost frame (mid-trial)
K = 18  # guard [samples]


def test_guard_extends_lost_frames_only_not_the_masked_start() -> None:
    ok = np.ones(40, bool)
    ok[:5] = False  # masked start of the task (pre-roll)
    ok[20] = False  # one lost frame
    g = dropout_guard(ok, 4)
    expect = ok.copy()
    expect[21:25] = False
    np.testing.assert_array_equal(g, expect)
    np.testing.assert_array_equal(dropout_guard(ok, 0), ok)
    end = np.ones(10, bool)
    end[8] = False  # a lost frame near the end: the guard stops at the horizon
    assert dropout_guard(end, 4).tolist() == [True] * 8 + [False, False]


def test_settling_samples_of_a_first_order_step() -> None:
    h = 0.5 ** np.arange(1, 40)  # s_k = 1 - 0.5^(k+1): within 1 % from k = 6 (0.5^7 < 0.01)
    assert settling_samples(h, 0.01) == 7
    assert settling_samples(np.r_[1.0, np.zeros(9)]) == 1


def _run(plant, P, reference, tmp_path, guard: int, kick_model: KickModel | None = None):
    """Exact model; trial 3 loses frame J0, and the loop's reaction to it (a 3° transient
    decaying over the guard) is added to the output of that trial only."""
    w = ILCWeights.create(N, DT, 1.0, 1e-2, 1e-5)
    solver = NormOptimalILC.from_system(plant, w)
    Q, L = solver.learning_matrices()
    axes = {"a": AxisProblem(output_window(reference, N), solver)}
    kick = np.zeros(N)
    k = np.arange(K)
    kick[J0 + 1 : J0 + 1 + K] = np.radians(3.0) * np.sin(np.pi * k / 6) * 0.8**k
    errors: list[float] = []

    def trial(u, index):
        y = serial_output(P, reference, u["a"])
        if index == 2:
            y = y + kick
            return TrialOutcome({"a": y}, mask={"a": np.arange(N) != J0})
        errors.append(float(np.linalg.norm(output_window(reference, N) - y)))
        return TrialOutcome({"a": y})

    cfg = DriverConfig(6, correction_bound=1.0, dropout_guard_samples=guard)
    cert = {"a": certify(Q, L, {"true": P})}
    d = LearningDriver(axes, trial, tmp_path, cfg, cert, kick_model=kick_model)
    d.run()
    return errors, d.state.history


def test_transient_after_a_lost_frame_is_not_learned(plant, P, reference, tmp_path) -> None:
    unguarded, _ = _run(plant, P, reference, tmp_path / "off", 0)
    guarded, hist = _run(plant, P, reference, tmp_path / "on", K)
    # Trial 4 follows the kicked trial: without the guard it carries the learned (inverted)
    # transient, with the guard only what the clean learning leaves (exact model: it shrinks).
    assert guarded[2] < guarded[1]
    assert unguarded[2] > 3 * guarded[2]
    # the kicked trial's metrics still contain the transient (the error the arm had)
    assert hist[2]["axes"]["a"]["max_deg"] > 1.5  # the kick peaks at 1.66°


SLOW = 2.0  # κη [1/s] of a slow (delay-aware, low crossover) loop; the fixture's is 20


def _ramp_with_lost_frame(n: int = N, j: int = J0, slope_deg: float = 3.0):
    """Output window ramping ``slope_deg`` per sample, frame ``j`` lost."""
    y = np.radians(slope_deg) * np.arange(n, dtype=float)
    ok = np.ones(n, bool)
    ok[j] = False
    return y, ok


def test_lost_frame_injects_held_minus_interpolated_angle_at_the_next_input() -> None:
    y, ok = _ramp_with_lost_frame(20, 8, 3.0)
    ok[:3] = False  # a masked start (pre-roll) injects nothing
    ok[15:] = False  # nor a run to the end (its reaction lies beyond the horizon)
    delta = lost_frame_input(y, ok)
    # held y_7, truth (y_7 + y_9) / 2 = y_8: w = -3 deg, entering as delta_9 = +3 deg
    expect = np.zeros(20)
    expect[9] = np.radians(3.0)
    np.testing.assert_allclose(delta, expect, atol=1e-15)
    ok2 = np.ones(20, bool)
    ok2[8:11] = False  # three lost frames: w_i = y_7 - interp(y_7, y_11)
    np.testing.assert_allclose(np.degrees(lost_frame_input(y, ok2))[9:12], [3.0, 6.0, 9.0])
    still = np.full(20, 0.3)  # a still phase: the held angle is the true one
    assert not np.any(lost_frame_input(still, ok2))


def test_a_kick_above_the_error_level_masks_its_predicted_support(plant) -> None:
    y, ok = _ramp_with_lost_frame()
    h = markov_parameters(plant, N)
    rng = np.random.default_rng(0)
    e = np.radians(0.2) * rng.standard_normal(N)  # the trial's error (non-repetitive level)
    keep, theta = kick_guard(ok, y, e, h)
    env = predicted_kick(y, ok, h)
    assert theta == error_level(e, ok)
    assert 0.15 < np.degrees(theta) < 0.25  # 1.4826 × median |e| estimates σ = 0.2°
    assert env.max() > 3 * theta  # the kick matters
    above = np.nonzero(env > 0.01 * env.max())[0]
    expect = ok.copy()
    expect[above[0] : above[-1] + 1] = False
    np.testing.assert_array_equal(keep, expect)
    # the span starts at the first output the frame can move and is one contiguous block that
    # outlasts the part above θ (the linear prediction underestimates the arm's reaction)
    guarded = np.nonzero(ok & ~keep)[0]
    assert guarded[0] == J0 + 1
    np.testing.assert_array_equal(guarded, np.arange(J0 + 1, J0 + 1 + guarded.size))
    assert guarded.size > np.sum(env > theta) + 3
    # the kick is the loop's response to the held frame: delta_{J0+1} = +3° through h
    np.testing.assert_allclose(
        env[J0 + 1 :], np.radians(3.0) * np.abs(h[: N - J0 - 1]), rtol=1e-9, atol=1e-15
    )


def test_fast_loop_masks_its_kick_slow_loop_and_still_phase_mask_nothing(plant) -> None:
    y, ok = _ramp_with_lost_frame()
    e = np.full(N, np.radians(0.2))
    slow = closed_loop_example(SLOW, 0.02, DT)
    fast_h, slow_h = markov_parameters(plant, N), markov_parameters(slow, N)
    fast_keep, _ = kick_guard(ok, y, e, fast_h)
    slow_keep, _ = kick_guard(ok, y, e, slow_h)
    n_fast, n_slow = int(np.sum(ok & ~fast_keep)), int(np.sum(ok & ~slow_keep))
    # fast: the kick peaks above the error level, the guard covers its support
    assert predicted_kick(y, ok, fast_h).max() > 3 * np.radians(0.2)
    assert 5 <= n_fast <= settling_samples(fast_h) + 5
    # slow: a long 1 % settling time (the former guard), but a kick below the error level
    assert predicted_kick(y, ok, slow_h).max() < np.radians(0.2)
    assert settling_samples(slow_h) > 50 and n_slow == 0
    # a still phase predicts no kick, whatever the loop
    keep, theta = kick_guard(ok, np.zeros(N), e, fast_h)
    assert theta == error_level(e, ok) and np.array_equal(keep, ok)
    # the error level decides: with a trial error above the kick, nothing is masked
    big = np.full(N, 2 * predicted_kick(y, ok, fast_h).max())
    assert np.array_equal(kick_guard(ok, y, big, fast_h)[0], ok)


def test_each_lost_frame_is_judged_by_its_own_kick(plant) -> None:
    h = markov_parameters(plant, N)
    y = np.radians(3.0) * np.minimum(np.arange(N), 80)  # ramp, still from sample 80 on
    ok = np.ones(N, bool)
    ok[[40, 100]] = False  # one lost frame on the ramp, one in the still phase
    assert len(lost_frame_inputs(y, ok)) == 2
    keep, _ = kick_guard(ok, y, np.full(N, np.radians(0.2)), h)
    guarded = np.nonzero(ok & ~keep)[0]
    assert guarded.size and guarded[0] == 41 and guarded[-1] < 80  # only the ramp's frame


def test_extra_delay_widens_the_envelope_by_its_samples(plant) -> None:
    y, ok = _ramp_with_lost_frame()
    h = markov_parameters(plant, N)
    k0, k2 = predicted_kick(y, ok, h), predicted_kick(y, ok, h, extra_delay=2)
    np.testing.assert_allclose(
        k2[J0 + 3 :], np.maximum.reduce([k0[J0 + 3 :], k0[J0 + 2 : -1], k0[J0 + 1 : -2]])
    )
    e = np.full(N, np.radians(0.2))
    n0 = np.sum(~kick_guard(ok, y, e, h)[0])
    n2 = np.sum(~kick_guard(ok, y, e, h, extra_delay=2)[0])
    assert n2 == n0 + 2


def _lost_frame_run(plant, P, reference, tmp_path, kick_model: KickModel | None):
    """Exact model; in trial 3 frame J0 is lost during the ramp and the loop reacts to the held
    angle as the model says (its response to the reference-equivalent input δ is added)."""
    w = ILCWeights.create(N, DT, 1.0, 1e-2, 1e-5)
    solver = NormOptimalILC.from_system(plant, w)
    Q, L = solver.learning_matrices()
    ref = output_window(reference, N)
    axes = {"a": AxisProblem(ref, solver)}
    j0 = int(np.argmax(np.abs(np.diff(ref))))  # the steepest sample of the ramp
    errors: list[float] = []
    hist: list[dict] = []

    def trial(u, index):
        y = serial_output(P, reference, u["a"])
        if index == 2:
            ok = np.arange(N) != j0
            y = y + P @ lost_frame_input(y, ok)
            return TrialOutcome({"a": y}, mask={"a": ok})
        errors.append(float(np.linalg.norm(ref - y)))
        return TrialOutcome({"a": y})

    cfg = DriverConfig(6, correction_bound=1.0)
    cert = {"a": certify(Q, L, {"true": P})}
    d = LearningDriver(axes, trial, tmp_path, cfg, cert, kick_model=kick_model)
    d.run()
    hist = d.state.history
    return errors, hist


def test_driver_does_not_learn_the_predicted_kick(plant, P, reference, tmp_path) -> None:
    km = KickModel({"a": markov_parameters(plant, N)})
    unguarded, _ = _lost_frame_run(plant, P, reference, tmp_path / "off", None)
    guarded, hist = _lost_frame_run(plant, P, reference, tmp_path / "on", km)
    assert guarded[2] < guarded[1]  # the trial after the kick kept improving
    assert unguarded[2] > 2 * guarded[2]
    rec = hist[2]["axes"]["a"]
    assert rec["guarded_samples"] >= 1 and rec["guard_threshold_deg"] > 0
    assert all(h["axes"]["a"]["guarded_samples"] == 0 for i, h in enumerate(hist) if i != 2)


def test_learn_step_predicts_kicks_with_its_nominal_loop(tmp_path: Path) -> None:
    from tests.test_learn_cli import _model

    from softarm.config import StackConfig
    from softarm.model.lpv import LPVModel
    from softarm.tasks import learning as lt
    from softarm.tasks import track_experiment as te

    model = LPVModel.load(_model(tmp_path / "m.json"))
    fb = te.feedback_config(StackConfig(), model)
    km = lt.kick_model(model, fb, 150)
    nominal = lt.nominal_systems(model, fb)
    for a in ("alpha", "beta"):
        np.testing.assert_array_equal(km.markov[a], markov_parameters(nominal[a], 150))
    assert km.extra_delay == lt.delay_spread_samples(model, fb) + 1
    lifted = lifted_matrix(nominal["beta"], 150)
    np.testing.assert_allclose(lifted[:, 0], km.markov["beta"])
