"""softarm report's object-mass section: per-trial rows, the tolerance band, the figure."""

from __future__ import annotations

from pathlib import Path

import pytest

from softarm.report.mass import make_mass_figure, mass_html, mass_rows, summary
from softarm.report.rundir import RunData


def _trial(m: float, est: float, ok: bool, conv: float | None = 0.1) -> dict:
    return {
        "trial": 0,
        "success": ok,
        "cause": None if ok else "tray_collision",
        "truth": {"object_mass_kg": m},
        "mass": {"estimate_at_eject_kg": est, "time_to_converge_s": conv},
    }


TRIALS = [
    _trial(0.3, 0.329, True),  # +9.7 %: inside
    _trial(0.3, 0.26, False),  # −13 %: outside
    _trial(0.1, 0.114, True),  # +14 g: inside (15 g is the larger bound below 0.15 kg)
    _trial(0.1, 0.0, False, None),  # no seal: no estimate
    {"trial": 4, "success": True},  # a trial without mass data is left out
]


def test_rows_apply_the_larger_of_ten_percent_and_fifteen_grams() -> None:
    rows = mass_rows(TRIALS)
    assert [r["within"] for r in rows] == [True, False, True, False]
    s = summary(rows)
    assert (s["trials"], s["successes"], s["within_tolerance"]) == (4, 2, 2)
    assert s["not_converged"] == 1
    assert s["max_abs_error_rel"] == pytest.approx(1.0)


def test_figure_and_section(tmp_path: Path) -> None:
    run = RunData(root=tmp_path, trials=TRIALS)
    path = make_mass_figure(run)
    assert path is not None and path.stat().st_size > 0
    html = mass_html(run, "figures/mass.png")
    assert "2 of 4 trials succeeded" in html and "within max(10 %, 15 g)" in html
    assert mass_html(RunData(root=tmp_path, trials=[{"trial": 0}]), None) == ""


def test_no_mass_figure_when_the_mass_was_known(tmp_path: Path) -> None:
    """Told the mass, the stack only logs an uncalibrated estimate: no figure, no section."""
    known = {"pick_and_place": {"object_mass_prior_kg": None}}
    run = RunData(root=tmp_path, trials=TRIALS, config=known)
    assert make_mass_figure(run) is None and mass_html(run, None) == ""
    unknown = {"pick_and_place": {"object_mass_prior_kg": [0.05, 0.35]}}
    run = RunData(root=tmp_path, trials=TRIALS, config=unknown)
    assert make_mass_figure(run) is not None and "2 of 4" in mass_html(run, "figures/mass.png")
