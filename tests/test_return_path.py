"""Stage return_path: the return coefficient chosen by the learnt return's measured score."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from softarm.config import ConfigError
from softarm.pipeline import learn as pl
from softarm.pipeline import return_path as rp
from softarm.pipeline.cell import StepResult
from softarm.pipeline.errors import UserError
from softarm.simconfig import load_config as _load

# measured max errors (α, β) [deg] the fake learning reports per return coefficient
MEASURED: dict[float, tuple[Any, Any]] = {0.2: (2.0, 0.5), 0.3: (1.2, 1.1), 0.5: (1.35, 0.6)}
# per repeat: at 0.45 bar one repeat draws a high gain (2.6° α); the others are below 0.35's
MEASURED_REPEATS: dict[float, tuple[Any, Any]] = {
    0.35: ([1.0] * 5, [0.3] * 5),
    0.45: ([0.7, 0.8, 2.6, 0.75, 0.7], [0.3] * 5),
    # the repeat scores measured by the stage (α carries them: β small), ×1.5 for α [deg]:
    # the nominal twin with the fill ceiling at seed 0, 0.3 and 0.5 bar
    0.31: ([1.5 * x for x in (0.49, 0.43, 0.64, 0.43, 0.56)], [0.1] * 5),
    0.51: ([1.5 * x for x in (0.42, 0.41, 1.47, 0.51, 0.90)], [0.1] * 5),
    # the arm with 30 % less actuation gain (robustness campaign, seed index 1)
    0.32: ([1.5 * x for x in (4.49, 4.95, 4.31, 4.73, 4.72)], [0.1] * 5),
    0.52: ([1.5 * x for x in (6.45, 7.51, 6.64, 8.38, 8.33)], [0.1] * 5),
    # three repeats each: no p-value of the test can reach 0.05 (smallest 1/20)
    0.33: ([1.5 * x for x in (0.50, 0.45, 0.60)], [0.1] * 3),
    0.53: ([1.5 * x for x in (0.52, 0.48, 0.70)], [0.1] * 3),
}


def load_config(path: None, sets: list[str]) -> Any:
    return _load(path, sets).stack()


def _fake_learn(cfg: Any, cell: Any, model: Any, task: str, work: Path, **kw: Any) -> StepResult:
    c = cfg.pick_and_place.stiffness_path_bar[2]
    if c not in MEASURED and c not in MEASURED_REPEATS:
        raise UserError(f"--task return: stiffness_path.return_bar = {c:g} outside the range")
    a, b = MEASURED[c] if c in MEASURED else MEASURED_REPEATS[c]
    rep_a, rep_b = (a, b) if isinstance(a, list) else ([a] * 5, [b] * 5)
    assert isinstance(rep_a, list) and isinstance(rep_b, list)
    mx = {"alpha": sum(rep_a) / len(rep_a), "beta": sum(rep_b) / len(rep_b)}
    return StepResult(
        "learn_return",
        {
            "converged_mean_over_repeats_deg": {"max_error_deg": mx},
            "floor_repeats": {"max_error_deg": {"alpha": rep_a, "beta": rep_b}},
        },
    )


def test_the_lowest_weighted_score_is_kept_and_a_refused_candidate_skipped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(pl, "learn_phase", _fake_learn)
    cfg = load_config(None, ["pick_and_place.return_bar_candidates=[0.2,0.3,0.5,0.9]"])
    rec = rp.choose(cfg, None, None, tmp_path, False)
    # scores max(α/1.5, β/1.0): 1.33, 1.1, 0.9 → 0.5 bar; 0.9 bar is refused and skipped
    assert rec["chosen_return_bar"] == 0.5
    assert [t["return_bar"] for t in rec["candidates"]] == [0.2, 0.3, 0.5, 0.9]
    assert "outside the range" in rec["candidates"][3]["skipped"]
    assert rp.chosen(cfg, tmp_path).pick_and_place.stiffness_path_bar[2] == 0.5
    # other weights, another choice: max(α/1, β/2) = 2.0, 1.2, 1.35 → 0.3 bar
    w = load_config(None, ["pick_and_place.return_bar_candidates=[0.2,0.3,0.5]",
                           "pick_and_place.return_score_weights_deg=[1.0,2.0]"])  # fmt: skip
    assert rp.choose(w, None, None, tmp_path / "w", False)["chosen_return_bar"] == 0.3


def test_no_learnable_candidate_is_a_named_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(pl, "learn_phase", _fake_learn)
    cfg = load_config(None, ["pick_and_place.return_bar_candidates=[0.9]"])
    with pytest.raises(UserError, match="return_bar_candidates"):
        rp.choose(cfg, None, None, tmp_path, False)
    assert rp.chosen(cfg, tmp_path) is cfg  # nothing chosen: the config as given


@pytest.mark.parametrize(
    "setting",
    ["pick_and_place.return_bar_candidates=[]", "pick_and_place.return_bar_candidates=[6]",
     "pick_and_place.return_score_weights_deg=[1.5,0]"],
)  # fmt: skip
def test_bad_candidates_or_weights_are_refused_by_name(setting: str) -> None:
    with pytest.raises(ConfigError, match=setting.split("=")[0].split(".")[1]):
        load_config(None, [setting])


def test_the_median_repeat_decides_not_one_high_gain_draw(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(pl, "learn_phase", _fake_learn)
    cfg = load_config(None, ["pick_and_place.return_bar_candidates=[0.35,0.45]"])
    rec = rp.choose(cfg, None, None, tmp_path, False)
    # means 1.0 and 1.11 (scores 0.67, 0.74) would keep 0.35; the medians, 0.67 and 0.5, 0.45
    assert rec["chosen_return_bar"] == 0.45
    assert rec["candidates"][1]["score"] == pytest.approx(0.75 / 1.5)
    assert rec["candidates"][1]["repeat_scores"][2] == pytest.approx(2.6 / 1.5)


@pytest.mark.parametrize(
    ("candidates", "sets", "kept", "lowest"),
    [
        ("[0.31,0.51]", [], 0.51, 0.31),  # a tie (p = 0.5): the stiffer return
        ("[0.32,0.52]", [], 0.32, 0.32),  # every repeat worse at 0.52 (p = 0.004): refused
        ("[0.31,0.51]", ["pick_and_place.return_choice_significance=0"], 0.31, 0.31),
        ("[0.33,0.53]", [], 0.33, 0.33),  # too few repeats for the test: the lowest score
    ],
)
def test_a_tie_keeps_the_stiffer_return_and_a_clearly_worse_one_is_refused(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    candidates: str,
    sets: list[str],
    kept: float,
    lowest: float,
) -> None:
    monkeypatch.setattr(pl, "learn_phase", _fake_learn)
    cfg = load_config(None, [f"pick_and_place.return_bar_candidates={candidates}", *sets])
    rec = rp.choose(cfg, None, None, tmp_path, False)
    assert (rec["chosen_return_bar"], rec["lowest_score_bar"]) == (kept, lowest)
    if candidates == "[0.31,0.51]" and not sets:
        assert rec["candidates"][1]["p_vs_lowest"] == pytest.approx(0.5, abs=0.05)
    if candidates == "[0.32,0.52]":
        assert rec["candidates"][1]["p_vs_lowest"] < 0.01
    assert rp.chosen(cfg, tmp_path).pick_and_place.stiffness_path_bar[2] == kept
