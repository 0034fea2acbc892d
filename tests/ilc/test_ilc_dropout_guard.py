"""A lost frame's transient is not learned: the guard after a dropout (driver and learn step)."""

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
    markov_parameters,
    output_window,
)
from softarm.ilc.driver import dropout_guard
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


def _run(plant, P, reference, tmp_path, guard: int):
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
    d = LearningDriver(axes, trial, tmp_path, cfg, {"a": certify(Q, L, {"true": P})})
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


def test_learn_step_guards_for_the_settling_time_of_its_nominal_loop(tmp_path: Path) -> None:
    from tests.test_learn_cli import _model

    from softarm.config import StackConfig
    from softarm.model.lpv import LPVModel
    from softarm.tasks import learning as lt
    from softarm.tasks import track_experiment as te

    model = LPVModel.load(_model(tmp_path / "m.json"))
    cfg = StackConfig()
    fb = te.feedback_config(cfg, model)
    g = lt.dropout_guard_samples(model, fb, 150)
    nominal = lt.nominal_systems(model, fb)
    h = markov_parameters(nominal["beta"], 150)
    assert g == settling_samples(h) and 5 <= g <= 50  # 0.1-1 s at 50 Hz
    s = np.cumsum(h)
    assert abs(s[g - 1] - s[-1]) <= 0.01 * abs(s[-1]) < abs(s[g - 2] - s[-1])
