"""The stack's judgement of a pick-and-place cycle (``tasks.cycle_record.cycle_score``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from softarm.tasks.cycle_record import cycle_score


def record(deviation: str | None = None, eject_alpha: float = 0.5) -> dict[str, object]:
    return {
        "rms_error_deg": {"alpha": 1.2, "beta": 0.6},
        "eject_max_error_deg": {"alpha": eject_alpha, "beta": 0.4},
        "seal_max_error_deg": {"alpha": 0.3, "beta": 0.2},
        "measured": {"deviation": deviation},
    }


def test_score_adds_rms_ejection_and_seal_errors_in_quadrature() -> None:
    want = math.sqrt(1.2**2 + 0.6**2 + 0.5**2 + 0.4**2 + 0.3**2 + 0.2**2)
    assert math.isclose(cycle_score(record()), want, rel_tol=1e-12)  # type: ignore[arg-type]


def test_a_drifting_ejection_raises_the_score_while_the_rms_stays() -> None:
    """The gain-30 arm's joint learning: (E) α 0.8 -> 4.6 deg at a cycle RMS of 1.2-1.5 deg."""
    early, late = cycle_score(record(eject_alpha=0.8)), cycle_score(record(eject_alpha=4.6))
    assert early is not None and late is not None and late > 2.0 * early


def test_a_measured_deviation_or_a_missing_error_fails_the_cycle() -> None:
    assert cycle_score(record("missed_pick")) is None
    assert cycle_score(record("load_lost")) is None
    assert cycle_score(record(eject_alpha=math.nan)) is None


def _learn(tmp_path: Path, failed_flags: list[bool]) -> tuple[list[np.ndarray], dict]:
    """Run the driver on the stand-in axis, one trial per flag (True: measured as failed);
    return the correction each trial ran and the warm start."""
    from softarm.ilc import DriverConfig, LearningDriver, TrialOutcome
    from tests.ilc.test_ilc_driver_best import axis

    prob, P = axis()
    failed = iter(failed_flags)
    inputs: list[np.ndarray] = []

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        inputs.append(u["a"].copy())
        return TrialOutcome({"a": P @ u["a"]}, failed=next(failed))

    warm = {"a": np.full(prob.solver.n, 0.01)}
    d = LearningDriver(
        {"a": prob}, trial, tmp_path, DriverConfig(len(failed_flags)), None,
        override_certificate=True, initial_correction=warm,
    )  # fmt: skip
    d.run()
    return inputs, warm


def test_last_good_correction_is_the_one_the_last_unfailed_trial_ran(tmp_path: Path) -> None:
    """With an object of unknown mass the joint learning uses the correction of its last valid,
    not failed trial: a failed last trial (a missed pick) falls back to the one before it."""
    from softarm.tasks.pick_and_place_run import last_good_correction

    inputs, warm = _learn(tmp_path, [False, False, False, True])
    got = last_good_correction(tmp_path, warm)
    assert got is not None and got[0] == 3
    assert np.array_equal(got[1]["a"], inputs[2]) and not np.array_equal(inputs[2], inputs[0])


def test_mean_good_correction_averages_the_last_half_without_the_failed(tmp_path: Path) -> None:
    """With an object of unknown mass the trials use the mean of the corrections that the last
    half of the joint learning ran, leaving out a trial the stack measured as failed."""
    from softarm.tasks.pick_and_place_run import mean_good_correction

    inputs, warm = _learn(tmp_path, [False, False, False, False, True, False])
    got = mean_good_correction(tmp_path, warm)
    # trials 4-6 are the last half; trial 5 failed: the mean of what trials 4 and 6 ran
    assert got is not None and got[0] == 6
    want = (inputs[3] + inputs[5]) / 2.0
    assert np.allclose(got[1]["a"], want, rtol=0, atol=1e-15)
    assert not np.allclose(want, inputs[5]) and not np.allclose(want, inputs[3])
