"""Learning keeps its best: the trial index from the driver, judging against the best, the
trial's own score, and the constrained update in the loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from softarm.ilc import (
    AxisProblem,
    DriverConfig,
    ILCWeights,
    LearningDriver,
    NormOptimalILC,
    TrialOutcome,
    closed_loop_example,
    lifted_matrix,
)
from softarm.ilc.constrained import ActuationLimits, ConstrainedNormOptimalILC, LoopModel

N, DT = 40, 0.02


def axis() -> tuple[AxisProblem, np.ndarray]:
    sys = closed_loop_example(20.0, 0.05, DT)
    w = ILCWeights.create(N, DT, 1.0, 0.05, 0.0)
    ref = np.radians(20.0) * np.sin(np.linspace(0, np.pi, N)) ** 2
    return AxisProblem(ref, NormOptimalILC.from_system(sys, w)), lifted_matrix(sys, N)


def test_driver_hands_the_trial_index_with_its_offset(tmp_path: Path) -> None:
    prob, P = axis()
    seen: list[int] = []

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        seen.append(index)
        return TrialOutcome({"a": P @ u["a"]})

    LearningDriver(
        {"a": prob}, trial, tmp_path, DriverConfig(4), None, override_certificate=True,
        index_offset=1000,
    ).run()  # fmt: skip
    assert seen == [1000, 1001, 1002, 1003]


def test_slow_drift_away_from_the_best_is_reverted(tmp_path: Path) -> None:
    """Scores 1.0, then +6 % per trial: never +10 % over the last, but over the best by trial 3;
    with ``best_growth_limit`` 1.10 and patience 2 the driver reverts to the best correction at
    trial 4 and raises W_Δu (with the default, judged against the last only, it never would)."""
    prob, P = axis()
    scores = iter([1.0, 1.06, 1.12, 1.19, 1.26, 1.0, 1.0])
    inputs: list[np.ndarray] = []

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        inputs.append(u["a"].copy())
        return TrialOutcome({"a": P @ u["a"]}, score=next(scores))

    cfg = DriverConfig(6, best_growth_limit=1.10)
    d = LearningDriver({"a": prob}, trial, tmp_path, cfg, None, override_certificate=True)
    d.run()
    actions = [h["action"] for h in d.state.history]
    assert actions[:4] == ["update", "update", "update", "revert"]
    assert d.state.du_scale == 4.0 and d.state.best_trial == 1
    assert np.array_equal(inputs[4], inputs[0])  # the best (trial 1) correction is re-applied
    assert np.array_equal(d.best_correction["a"], inputs[0])


def test_constrained_update_is_used_when_the_trial_reports_its_actuation(tmp_path: Path) -> None:
    sys_a, sys_b = closed_loop_example(20.0, 0.05, DT), closed_loop_example(15.0, 0.05, DT)
    w = ILCWeights.create(N, DT, 1.0, 0.05, 0.0)
    loops = {
        "alpha": LoopModel(sys_a, np.array([[-1.0, 0.0]]), 1.0),
        "beta": LoopModel(sys_b, np.array([[-1.0, 0.0]]), 1.0),
    }
    P = {a: lifted_matrix(m.angle, N) for a, m in loops.items()}
    G = {a: m.actuation_matrix(N) for a, m in loops.items()}
    t = np.arange(N + 1) * DT
    r = {"alpha": np.radians(40) * np.clip(t / 0.2, 0, 1), "beta": np.zeros(N + 1)}
    axes = {a: AxisProblem(r[a][1:], NormOptimalILC(P[a], w)) for a in loops}
    lim = ActuationLimits(np.full(N, 1.0), 3.0, 2.5, 3.0, 0.0, DT)
    con = ConstrainedNormOptimalILC(loops, lim)
    dps = []

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        dp = {a: G[a] @ (r[a][:N] + u[a]) for a in loops}
        dps.append(dp)
        return TrialOutcome({a: P[a] @ (r[a][:N] + u[a]) for a in loops}, actuation=dp)

    d = LearningDriver(
        axes, trial, tmp_path, DriverConfig(6), None, override_certificate=True, constrained=con
    )
    d.run()
    recs = d.state.history
    assert all(h["constraints"]["status"] for h in recs)
    assert any(h["constraints"]["active"] for h in recs)
    # every trial after the first (exact actuation model) respects the rate limit
    for dp in dps[1:]:
        assert lim.violation(dp)["rate"] <= 1e-6


def test_a_failed_trial_is_never_the_best_and_counts_as_worse(tmp_path: Path) -> None:
    """A trial the stack measured as failed (e.g. a missed pick, whose mask leaves only phase I
    and so a small norm) scores 0.1 here, far below the others: it must not become the best,
    and two failed trials in a row revert to the best correction (raising W_Δu)."""
    prob, P = axis()
    plan = iter([(1.0, False), (0.9, False), (0.1, True), (0.1, True), (1.0, False)])
    inputs: list[np.ndarray] = []

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        inputs.append(u["a"].copy())
        s, failed = next(plan)
        return TrialOutcome({"a": P @ u["a"]}, score=s, failed=failed)

    d = LearningDriver(
        {"a": prob}, trial, tmp_path, DriverConfig(5), None, override_certificate=True
    )
    d.run()
    hist = d.state.history
    assert d.state.best_trial == 2 and np.array_equal(d.best_correction["a"], inputs[1])
    assert [h["action"] for h in hist][:4] == ["update", "update", "update", "revert"]
    assert hist[2]["failed"] and hist[2]["score"] is None
    assert d.state.du_scale == 4.0
    assert np.array_equal(inputs[4], inputs[1])  # the best (trial 2) is re-applied


def test_a_stopped_trial_returns_to_the_best_correction(tmp_path: Path) -> None:
    """A protective stop caused by the command: retried unchanged, the correction would stop the
    arm again, so the driver skips the trial (no update from it) and returns to the best
    correction with W_Δu raised. A stop at the best itself is only skipped (a dropout or a
    disturbance is not the correction's doing); the consecutive count still aborts."""
    prob, P = axis()
    inputs: list[np.ndarray] = []
    # trips at the 3rd trial (after two updates) and at the 4th (the best, re-applied)
    trips = iter([False, False, True, True, False, False])

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        inputs.append(u["a"].copy())
        t = next(trips)
        return TrialOutcome({"a": P @ u["a"]}, valid=not t, command_fault=t)

    d = LearningDriver(
        {"a": prob}, trial, tmp_path, DriverConfig(6), None, override_certificate=True
    )
    d.run()
    hist = d.state.history
    acts = [h["action"] for h in hist]
    assert acts[:5] == ["update", "update", "revert", "skip", "update"]
    assert not hist[2]["valid"] and not hist[3]["valid"]
    best = int(np.argmin([hist[0]["error_norm"], hist[1]["error_norm"]]))  # before the stop
    assert np.array_equal(inputs[3], inputs[best])  # the best, after the stop
    assert np.array_equal(inputs[4], inputs[best])  # a stop at the best: retried as is
    assert d.state.du_scale == 4.0 and d.state.n_invalid == 2
    # an invalid trial that was not stopped (e.g. too many lost frames) is retried unchanged
    prob, P = axis()
    inputs.clear()
    plan = iter([True, False, True, True])

    def lost(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        inputs.append(u["a"].copy())
        return TrialOutcome({"a": P @ u["a"]}, valid=next(plan))

    d2 = LearningDriver(
        {"a": prob}, lost, tmp_path / "b", DriverConfig(4), None, override_certificate=True
    )
    d2.run()
    assert [h["action"] for h in d2.state.history] == ["update", "skip", "update", "update"]
    assert np.array_equal(inputs[1], inputs[2]) and d2.state.du_scale == 1.0
