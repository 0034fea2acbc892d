"""Inputs are validated before any experiment runs (issue: a bad ``--model`` was noticed only
after the Lissajous stage): a refused command leaves no experiment behind."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from softarm.cli import app
from tests.test_learn_cli import _model

runner = CliRunner()


def _implausible(path: Path) -> Path:
    data = json.loads(_model(path).read_text())
    data["axes"]["alpha"]["eta"]["coeffs"] = [1e9]  # η = 1e9 N m/bar: no pneumatic joint
    path.write_text(json.dumps(data))
    return path


def test_pick_and_place_refuses_a_bad_model_before_the_first_stage(tmp_path: Path) -> None:
    out = tmp_path / "run"
    model = _implausible(tmp_path / "bad.json")
    res = runner.invoke(app, ["pick-and-place", "--model", str(model), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert "implausible model" in res.output and "eta" in res.output
    assert not (out / "lissajous").exists()


def test_track_and_learn_refuse_a_bad_model_before_running(tmp_path: Path) -> None:
    model = _implausible(tmp_path / "bad.json")
    for cmd in (["track"], ["learn", "--task", "return"]):
        out = tmp_path / cmd[0]
        res = runner.invoke(app, [*cmd, "--model", str(model), "--out", str(out)])
        assert res.exit_code == 2, res.output
        assert "implausible model" in res.output
        assert not (out / "signals_with_load.h5").exists()
        assert not (out / "learning").exists()
