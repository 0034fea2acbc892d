"""Resume is exact: a run extended by ``--resume`` equals an uninterrupted one of the same seed.

The twin carries its slow state (pose, creep) from trial to trial; the run keeps a snapshot of it
after every completed trial (:mod:`softarm.pipeline.cell_state`), so the trial after a resume
starts where the interrupted session left the arm, not from rest.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from softarm.cli import app
from tests.test_learn_cli import FAST, _model

runner = CliRunner()


def _iterations(out: Path) -> list[dict]:  # type: ignore[type-arg]
    return [json.loads(p.read_text()) for p in sorted((out / "trials").glob("iter_*.json"))]


@pytest.mark.parametrize("gain_rel", [0.0, 0.1], ids=["plain", "gain_normalised"])
def test_learn_resumed_is_bit_identical_to_uninterrupted(tmp_path: Path, gain_rel: float) -> None:
    """Also with the per-trial gain normalisation, whose reference (the earlier trials' holds)
    the resumed session continues from ``gain_reference.json``."""
    model = _model(tmp_path / "m.json")
    gain = ["--set", f"control.trial_gain_max_rel={gain_rel}"]
    base = ["learn", "--task", "return", "--model", str(model), *FAST, *gain]
    whole, split = tmp_path / "whole", tmp_path / "split"
    assert runner.invoke(app, [*base, "--iterations", "3", "--out", str(whole)]).exit_code == 0
    assert runner.invoke(app, [*base, "--iterations", "1", "--out", str(split)]).exit_code == 0
    res = runner.invoke(app, [*base, "--iterations", "3", "--out", str(split), "--resume"])
    assert res.exit_code == 0, res.output
    a, b = _iterations(whole), _iterations(split)
    assert len(a) == len(b) == 4
    for ra, rb in zip(a, b, strict=True):
        assert ra["measured"] == rb["measured"]  # exact, sample for sample
    ma = json.loads((whole / "metrics.json").read_text())
    mb = json.loads((split / "metrics.json").read_text())
    assert ma["rms_error_deg"] == mb["rms_error_deg"]
    assert ma["non_repetitive_floor_deg"] == mb["non_repetitive_floor_deg"]
    saved = (split / "gain_reference.json").exists()
    assert saved == (gain_rel > 0)
    if saved:  # the holds of the four learning trials, not the floor's repeats
        saved = json.loads((split / "gain_reference.json").read_text())
        assert len(saved["holds_bar"]) == 4 and saved["trials"] == 4
