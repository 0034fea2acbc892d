"""``softarm learn``: files and keys, certificate refusal (exit 2), SIGKILL then --resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from softarm.cli import app
from softarm.config import Safety
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

runner = CliRunner()
FAST = [
    "--set",
    "learning.settle_s=0.3",
    "--set",
    "learning.preroll_s=0.4",
    "--set",
    "learning.repeats=2",
    "--set",
    "experiments.tracking.hold_after_s=0.4",
]


def _model(path: Path, eta_rel_std: float | None = None) -> Path:
    """Plausible identified model file (a parameter sheet, not the twin's internals)."""
    cov = None if eta_rel_std is None else (((eta_rel_std * 8.5) ** 2,),)
    ax = AxisModel(
        eta=ParamPolynomial((8.5,), cov),
        T=ParamPolynomial((0.01,)),
        d=ParamPolynomial((0.1,)),
        k=ParamPolynomial((-1.0, 10.0)),
    )
    LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax).save(path)
    return path


def test_learn_writes_metrics_figures_and_refuses_existing_dir(tmp_path: Path) -> None:
    model, out = _model(tmp_path / "m.json"), tmp_path / "run"
    args = ["learn", "--task", "return", "--iterations", "2", "--model", str(model), *FAST]
    res = runner.invoke(app, [*args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    for key in ("rms_error_deg", "max_error_deg"):
        assert set(m[key]) == {"alpha", "beta"} and all(len(v) == 3 for v in m[key].values())
    assert set(m["non_repetitive_floor_deg"]) == {"alpha", "beta"}
    assert {"sigma_max", "spectral_radius"} <= set(m["certificate"])
    assert m["rms_error_deg"]["alpha"][-1] < m["rms_error_deg"]["alpha"][0]
    # the commanded pressures of every iteration and repeat, within the 3 bar clip
    top, cut = m["setpoint_max_bar"], m["clamped_samples"]
    assert len(top) == len(cut) == 3 and all(1.0 < v <= 3.0 for v in top)
    assert all(isinstance(c, int) and c >= 0 for c in cut)
    # what the bellows reached: above p̄ while the arm moves, and within SAFETY.md R1's bound on
    # the peak (the limit + the margin; the pressure loop may overshoot a setpoint at the limit)
    peak = Safety().max_pressure_bar + Safety().trip_margin_bar
    assert len(m["measured_max_bar"]) == 3 and all(1.0 < v < peak for v in m["measured_max_bar"])
    assert len(m["repeat_pressure"]) == 2 and all(
        p["setpoint_max_bar"] <= 3.0 for p in m["repeat_pressure"]
    )
    for f in ("iterations.png", "convergence.png"):
        assert (out / "figures" / f).stat().st_size > 10_000
    assert len(list((out / "trials").glob("iter_*.json"))) == 3
    assert runner.invoke(app, [*args, "--out", str(out)]).exit_code == 2  # no --force


def test_failed_certificate_exits_2_with_a_clear_message(tmp_path: Path) -> None:
    model = _model(tmp_path / "m.json", eta_rel_std=2.0)  # η ± 2σ spans ×5: not certifiable
    args = ["learn", "--task", "return", "--iterations", "2", "--model", str(model), *FAST]
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "r")])
    assert res.exit_code == 2, res.output
    assert "certificate failed" in res.output and "--override-certificate" in res.output
    assert not (tmp_path / "r" / "learning").exists()  # no trial was run


def _manifest(out: Path) -> list[dict]:  # type: ignore[type-arg]
    p = out / "learning" / "manifest.jsonl"
    if not p.exists():
        return []
    return [json.loads(x) for x in p.read_text().splitlines() if x.endswith("}")]


@pytest.mark.realtime  # it kills the run within a wall-clock deadline
def test_sigkill_then_resume_loses_and_repeats_nothing(tmp_path: Path) -> None:
    model, out = _model(tmp_path / "m.json"), tmp_path / "run"
    n_iter = 40
    cmd = [
        sys.executable,
        "-c",
        "from softarm.cli import app; app()",
        "learn",
        "--task",
        "return",
        "--iterations",
        str(n_iter),
        "--model",
        str(model),
        "--out",
        str(out),
        *FAST,
    ]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while len(_manifest(out)) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _manifest(out)
    assert 3 <= len(before) < n_iter + 1, "the kill must land in the middle of learning"
    res = subprocess.run([*cmd, "--resume"], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    after = _manifest(out)
    assert [r["trial"] for r in after] == list(range(1, n_iter + 2))  # each trial exactly once
    assert after[: len(before)] == before  # completed trials untouched
    m = json.loads((out / "metrics.json").read_text())
    assert len(m["rms_error_deg"]["alpha"]) == n_iter + 1


@pytest.mark.slow
def test_learn_carry_end_to_end_on_the_twin(tmp_path: Path) -> None:
    # default identification, then 10 updates with the load mounted: the paper's accuracy
    # (α RMS 0.32°, max 1.4°) or within 1.2× the floor; margin 1.5× for seed-to-seed spread.
    out = tmp_path / "carry"
    res = runner.invoke(app, ["learn", "--task", "carry", "--iterations", "10", "--out", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    conv = m["converged_mean_over_repeats_deg"]["rms_error_deg"]["alpha"]
    assert conv < 1.5 * max(0.32, 1.2 * m["non_repetitive_floor_deg"]["alpha"])
    # the max after learning below the paper's (1.4°, Sec. VI-A) and below a third of iteration
    # 0's (with the default reference prefilter iteration 0 is already ≈ 4°, not ≈ 23°)
    assert m["max_error_deg"]["alpha"][-1] < min(1.4, m["max_error_deg"]["alpha"][0] / 3)


@pytest.mark.parametrize(
    ("task", "setting", "named"),
    [
        ("pick", "pick_and_place.approach_pbar_bar=1.5", "approach_pbar_bar"),
        ("return", "pick_and_place.stiffness_path_bar=[0,0,0.5]", "return_bar"),
    ],
)
def test_a_plan_outside_the_models_range_is_a_named_error(
    tmp_path: Path, task: str, setting: str, named: str
) -> None:
    model, out = _model(tmp_path / "m.json"), tmp_path / "run"
    args = ["learn", "--task", task, "--model", str(model), "--out", str(out), "--set", setting]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert named in res.output and "Traceback" not in res.output
