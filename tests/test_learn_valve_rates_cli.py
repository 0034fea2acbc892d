"""``softarm learn`` with ``learning.constraints``: the valves' rates measured first (RUN/valves)
and used by the constrained update; a bad ``--valve-rates`` file is a user error (exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from softarm.cli import app
from tests.test_learn_cli import FAST, _model

runner = CliRunner()


def test_constrained_learning_measures_and_uses_the_valve_rates(tmp_path: Path) -> None:
    model, out = _model(tmp_path / "m.json"), tmp_path / "run"
    args = ["learn", "--task", "return", "--iterations", "1", "--model", str(model), *FAST,
            "--set", "learning.constraints=true", "--out", str(out)]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    rates = json.loads((out / "valves" / "valve_rates.json").read_text())
    assert all(rates["vent"][b]["source"] == "identified" for b in "ABC")
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["valve_rates"]["vent"]["A"] == rates["vent"]["A"]  # what the update used


def test_a_bad_valve_rates_file_is_refused_with_its_name(tmp_path: Path) -> None:
    model, bad = _model(tmp_path / "m.json"), tmp_path / "v.json"
    bad.write_text("{}")
    args = ["learn", "--task", "return", "--iterations", "1", "--model", str(model), *FAST,
            "--set", "learning.constraints=true", "--valve-rates", str(bad),
            "--out", str(tmp_path / "run")]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert "--valve-rates" in res.output and "v.json" in res.output
    assert "Traceback" not in res.output
