"""The stack's judgement of a pick-and-place cycle (``tasks.cycle_record.cycle_score``)."""

from __future__ import annotations

import math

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
