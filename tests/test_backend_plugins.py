"""Backends as plug-ins: a file path, a module path and an entry point run the commands
unchanged; bad ``--backend`` values are one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from softarm.backends.registry import BackendCell, BackendSpecError, make_cell
from softarm.cli import app
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.simconfig import load_config
from tests.test_learn_cli import FAST as LEARN_FAST

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "linear_arm_backend.py"
runner = CliRunner()
QUICK = [
    "--set", "experiments.identification.n_levels=2",
    "--set", "experiments.identification.holdout_pbar_bar=null",
    "--set", "experiments.identification.delay_s=0",
    "--set", "learning.iterations=3", "--set", "learning.repeats=2",
]  # fmt: skip


def test_example_backend_through_identify_track_learn(tmp_path: Path) -> None:
    spec = f"{EXAMPLE}:LinearArm"
    res = runner.invoke(app, ["identify", "--backend", spec, "--out", str(tmp_path / "id"), *QUICK])
    assert res.exit_code == 0, res.output
    model = tmp_path / "id" / "model.json"
    k = LPVModel.load(model).axis_params("alpha", 1.1).k
    assert k == pytest.approx(9.4, rel=0.03)  # the example's stiffness (noise 0.01°)
    args = ["--backend", spec, "--model", str(model), *QUICK]
    res = runner.invoke(
        app, ["track", "--no-closed-loop-sine", "--out", str(tmp_path / "tr"), *args]
    )
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["learn", "--task", "return", "--out", str(tmp_path / "le"), *args])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "le" / "metrics.json").read_text())
    rms = m["rms_error_deg"]["alpha"]
    assert rms[-1] < 0.5 * rms[0]


def test_module_path_and_options_reach_the_backend() -> None:
    sys.path.insert(0, str(EXAMPLE.parent))
    try:
        cell = make_cell("linear_arm_backend:LinearArm", load_config(), 0, {"latency_steps": 2})
    finally:
        sys.path.remove(str(EXAMPLE.parent))
    assert isinstance(cell, BackendCell)
    b = cell.backend()
    assert b is cell.backend()  # one arm serves every step
    assert b._latency == 2  # type: ignore[attr-defined]


def _entry_point_site(tmp_path: Path) -> Path:
    """A minimal installed distribution ``myarm`` that declares ``softarm.backends``."""
    site = tmp_path / "site"
    dist = site / "myarm-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: myarm\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[softarm.backends]\nmyarm = linear_arm_backend:LinearArm\n"
    )
    (site / "linear_arm_backend.py").write_text(EXAMPLE.read_text())
    return site


def _example_arm_model(path: Path) -> Path:
    """The example arm's parameter sheet (its documented defaults η 8, T 3 ms, d 0.135,
    k 9.4 per axis) as the user would state it, over the configured p̄ range."""
    cfg = load_config()
    ax = AxisModel(
        eta=ParamPolynomial((8.0,)), T=ParamPolynomial((0.003,)),
        d=ParamPolynomial((0.135,)), k=ParamPolynomial((9.4,)),
    )  # fmt: skip
    pbar = tuple(cfg.arm.pbar_range_bar)
    LPVModel(cfg.arm.link_mass_kg, cfg.arm.radius_m, pbar, ax, ax).save(path)  # type: ignore[arg-type]
    return path


def test_entry_point_backend_runs_track_and_learn(tmp_path: Path) -> None:
    """A package that declares ``softarm.backends`` is found by name and runs ``track`` and
    ``learn`` (in subprocesses whose path holds the minimal installed distribution)."""
    site, model = _entry_point_site(tmp_path), _example_arm_model(tmp_path / "model.json")
    env = {**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{ROOT / 'src'}"}
    code = "from softarm.cli import app; app()"
    common = ["--backend", "myarm", "--model", str(model)]
    commands = {
        "tr": ["track", *common, "--no-closed-loop-sine", "--load-only"],
        "le": ["learn", *common, "--task", "return", "--iterations", "2", *LEARN_FAST],
    }
    for name, args in commands.items():
        out = subprocess.run(
            [sys.executable, "-c", code, *args, "--out", str(tmp_path / name)],
            capture_output=True, text=True, timeout=600, env=env,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
    assert (tmp_path / "tr" / "metrics.json").is_file()
    m = json.loads((tmp_path / "le" / "metrics.json").read_text())
    rms = m["rms_error_deg"]["alpha"]
    assert len(rms) == 3 and rms[-1] < 0.5 * rms[0]  # learning works through the entry point


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nonsense", "expected one of"),
        ("no_such_module_xyz:Arm", "cannot import"),
        ("missing_file.py:Arm", "does not exist"),
        (f"{EXAMPLE}:NoSuchName", "has no attribute"),
        ("json:dumps", "calling it failed"),
    ],
)
def test_bad_backend_is_a_one_line_error(spec: str, message: str, tmp_path: Path) -> None:
    res = runner.invoke(app, ["lissajous", "--backend", spec, "--out", str(tmp_path / "x")])
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output


def test_fake_backend_options_are_checked() -> None:
    with pytest.raises(BackendSpecError, match="unknown key"):
        make_cell("fake", load_config(), 0, {"stiffness": 1.0})
