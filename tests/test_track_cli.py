"""``softarm track``: exit codes, files, bad trajectory file; one end-to-end twin run (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm.cli import app
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

runner = CliRunner()


def _model(path: Path) -> Path:
    """A plausible identified model file (values of the twin's parameter sheet, not the twin)."""
    ax = AxisModel(
        eta=ParamPolynomial((8.5,)),
        T=ParamPolynomial((0.01,)),
        d=ParamPolynomial((0.1,)),
        k=ParamPolynomial((-1.0, 10.0)),
    )
    LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax).save(path)
    return path


def test_bad_trajectory_file_exits_2_naming_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "waypoints:\n  - {alpha_deg: 0, beta_deg: 0, pbar_bar: 1.0}\n"
        "  - {alpha_deg: 200, beta_deg: 0, pbar_bar: 1.0, duration_s: 0.5}\n"
    )
    model = _model(tmp_path / "m.json")
    res = runner.invoke(
        app,
        ["track", "--trajectory", str(bad), "--model", str(model), "--out", str(tmp_path / "r")],
    )
    assert res.exit_code == 2, res.output
    assert "alpha_deg" in res.output and "waypoint 1" in res.output


def test_missing_model_and_unknown_trajectory_exit_2(tmp_path: Path) -> None:
    res = runner.invoke(
        app, ["track", "--model", str(tmp_path / "no.json"), "--out", str(tmp_path / "a")]
    )
    assert res.exit_code == 2 and "--model" in res.output
    model = _model(tmp_path / "m.json")
    res = runner.invoke(
        app,
        ["track", "--trajectory", "zigzag", "--model", str(model), "--out", str(tmp_path / "b")],
    )
    assert res.exit_code == 2 and "zigzag" in res.output


def test_track_writes_metrics_and_figures(tmp_path: Path) -> None:
    model = _model(tmp_path / "m.json")
    out = tmp_path / "run"
    args = ["track", "--trajectory", "return", "--mass", "0.1", "--model", str(model)]
    res = runner.invoke(app, [*args, "--out", str(out), "--no-closed-loop-sine"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "rms_error_deg",
        "max_error_deg",
        "rms_error_deg_no_load",
        "rms_error_deg_with_load",
    ):
        assert set(m[key]) == {"alpha", "beta"} and all(np.isfinite(list(m[key].values())))
    assert m["stability"]["all_stable"] and m["stability"]["delay_samples"] == 1
    for f in ("tracking.png", "stability.png"):
        assert (out / "figures" / f).stat().st_size > 10_000
    res = runner.invoke(app, [*args, "--out", str(out), "--no-closed-loop-sine"])
    assert res.exit_code == 2  # existing run directory without --force


@pytest.mark.slow
def test_track_end_to_end_on_the_twin(tmp_path: Path) -> None:
    """Full run with the closed-loop sine; loaded and unloaded tracking similar (paper's point)."""
    model = _model(tmp_path / "m.json")
    out = tmp_path / "run"
    res = runner.invoke(app, ["track", "--model", str(model), "--out", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    a0, a1 = m["rms_error_deg_no_load"]["alpha"], m["rms_error_deg_with_load"]["alpha"]
    assert abs(a1 - a0) < 0.3 * a0  # similar with and without load
    assert (
        m["closed_loop_model"]["per_model"]["realised, delay 1 sample(s)"][
            "max_rel_error_below_5_hz"
        ]
        < 0.6
    )
    assert (out / "figures" / "closed_loop_model.png").exists()
