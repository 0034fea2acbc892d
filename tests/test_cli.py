"""Command line: help, run directories, bad input answered without a traceback."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import h5py
import pytest
import typer.main
from typer.testing import CliRunner

from softarm.cli import app

runner = CliRunner()
SHORT = [
    "--set",
    "experiments.lissajous.periods=2",
    "--set",
    "experiments.lissajous.settle_periods=1",
]


def test_help_everywhere() -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0 and "lissajous" in res.output
    for cmd in ("lissajous", "bench"):
        r = runner.invoke(app, [cmd, "--help"])
        assert r.exit_code == 0
        for opt in ("--out", "--seed", "--config", "--set", "--force"):
            assert opt in r.output, (cmd, opt)


def _commands() -> list[tuple[list[str], Any]]:
    """Every command of the application (groups and leaves), with its argv path."""
    found: list[tuple[list[str], Any]] = []

    def walk(cmd: Any, path: list[str]) -> None:
        found.append((path, cmd))
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, [*path, name])

    walk(typer.main.get_command(app), [])
    return found


def test_help_keeps_bracketed_units() -> None:
    # rich markup reads "[kg]" as a style tag and drops it, so help texts escape it as "\\[kg]";
    # every bracketed token of any command's help must come out of the rendered --help intact
    bracket = re.compile(r"\\?\[([^\]\s]+)\]")
    checked = 0
    for path, cmd in _commands():
        texts = [cmd.help or "", *(getattr(p, "help", None) or "" for p in cmd.params)]
        units = {m.group(1) for t in texts for m in bracket.finditer(t)}
        res = runner.invoke(app, [*path, "--help"])
        assert res.exit_code == 0, (path, res.output)
        for unit in units:
            assert f"[{unit}]" in res.output, (path, unit, res.output)
        assert "\\[" not in res.output, (path, res.output)
        checked += len(units)
    assert checked >= 5  # track --mass [kg], bench, pick-and-place, serial-latency x2


def test_lissajous_run_directory(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = runner.invoke(app, ["lissajous", "--out", str(out), *SHORT])
    assert res.exit_code == 0, res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["cross_coupling"]) == {"alpha_from_beta", "beta_from_alpha"}
    # Over seeds 0-7 the default twin gives couplings of 0.62-0.73 % (sd 0.03 %) and a
    # repeatability of 0.076-0.086° RMS (sd 0.003°): the bounds sit > 10 sd above the spread,
    # and well below what a broken allocation gives (a swapped axis couples ~100 %).
    cc = metrics["cross_coupling"]
    assert cc["alpha_from_beta"] < 0.01 and cc["beta_from_alpha"] < 0.01
    assert metrics["repeatability_deg"]["rms"] < 0.12
    assert (out / "config.yaml").is_file() and (out / "provenance.json").is_file()
    assert (out / "figures" / "lissajous.png").stat().st_size > 10_000
    with h5py.File(out / "signals.h5") as f:
        assert f["measured/alpha_rad"].shape == f["time_s"].shape
        assert "truth" in f and "command" in f
    # an existing run is never overwritten without --force, and nothing in it is lost
    before = (out / "metrics.json").read_bytes()
    res = runner.invoke(app, ["lissajous", "--out", str(out), *SHORT])
    assert res.exit_code == 2 and "--force" in res.output
    assert (out / "metrics.json").read_bytes() == before
    res = runner.invoke(app, ["lissajous", "--out", str(out), "--force", *SHORT])
    assert res.exit_code == 0


def test_bad_input_is_a_clear_error(tmp_path: Path) -> None:
    cases = [
        (["--set", "twin.mechanics.link_mass_kg=-1"], "twin.mechanics.link_mass_kg"),
        (["--set", "experiments.lissajous.pbar_bar=2.0"], "pbar_range_bar"),
        (["--set", "safety.max_pressure_bar=5"], "burst_pressure_bar"),
        (["--set", "timing.outer_rate_hz=33"], "must divide"),
        (["--set", "bogus.key=1"], "unknown key"),
        (["--config", str(tmp_path / "nope.yaml")], "does not exist"),
    ]
    for extra, needle in cases:
        res = runner.invoke(app, ["lissajous", "--out", str(tmp_path / "x"), *extra])
        assert res.exit_code == 2, (extra, res.output)
        assert needle in res.output, (extra, res.output)
        assert "Traceback" not in res.output
        assert not (tmp_path / "x" / "metrics.json").exists()


def test_bench_small(tmp_path: Path) -> None:
    out = tmp_path / "b"
    args = ["bench", "--out", str(out), "--duration-s", "1", "--batch-size", "2", "--repeats", "1"]
    res = runner.invoke(app, [*args, "--no-peer"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    for key in ("single_trial_real_time_factor", "batch_real_time_factor", "batch_size"):
        assert key in m
    assert m["single_trial_real_time_factor"] > 1.0 and m["batch_size"] == 2


@pytest.mark.realtime  # its link rows run against the wall clock
def test_faults_command_runs_the_matrix(tmp_path: Path) -> None:
    out = tmp_path / "f"
    res = runner.invoke(app, ["faults", "--out", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["faults_injected"] >= 13
    assert m["faults_handled"] == m["faults_injected"]
    assert m["non_finite_commands"] == 0 and m["trials_lost"] == 0
    from softarm.simconfig import load_config

    safety = load_config().safety
    assert m["max_pressure_bar"] < safety.max_pressure_bar + safety.trip_margin_bar
    rows = {r["fault"] for r in m["rows"]}
    assert {"leak", "SIGKILL mid-learning", "gap longer than the hold time"} <= rows


def test_version_prints_the_package_version() -> None:
    from softarm import __version__

    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"softarm {__version__}"
