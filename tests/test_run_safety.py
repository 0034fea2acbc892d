"""Run directories can never destroy user data: the CLI, SIGTERM, and a property-based test."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import softarm
from softarm.cli import app
from softarm.results import read_manifest
from softarm.store import RunDirError, open_run
from tests.test_store import hold

runner = CliRunner()
SRC = str(Path(softarm.__file__).resolve().parents[1])
SHORT = [
    "--set",
    "experiments.lissajous.periods=2",
    "--set",
    "experiments.lissajous.settle_periods=1",
]
CMD = [sys.executable, "-c", "from softarm.cli import app; app()"]


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (relative path → content)."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.is_symlink()
    }


def test_force_on_a_user_directory_keeps_the_file_and_exits_2(tmp_path: Path) -> None:
    d = tmp_path / "d"
    d.mkdir()
    (d / "thesis.tex").write_text("x\n")
    res = runner.invoke(app, ["lissajous", "--out", str(d), "--force", *SHORT])
    assert res.exit_code == 2 and "not a softarm run directory" in res.output
    assert (d / "thesis.tex").read_text() == "x\n" and os.listdir(d) == ["thesis.tex"]


def test_empty_out_exits_2_and_deletes_nothing(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("k")
    env = {**os.environ, "PYTHONPATH": SRC}
    res = subprocess.run(
        [*CMD, "lissajous", "--out", "", "--force", *SHORT],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("error: --out")
    assert os.listdir(tmp_path) == ["keep.txt"]


def test_bad_input_with_force_deletes_nothing(tmp_path: Path) -> None:
    run = tmp_path / "run"
    with open_run(run, command=["t"]) as s:
        s.write_json("metrics.json", {"a": 1})
        s.complete()
    before = snapshot(run)
    bad = ["--set", "twin.mechanics.link_mass_kg=-1"]
    res = runner.invoke(app, ["lissajous", "--out", str(run), "--force", *bad])
    assert res.exit_code == 2 and snapshot(run) == before


def test_lissajous_refuses_a_run_held_by_another_process(tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = hold(run, "lissajous")
    try:
        res = runner.invoke(app, ["lissajous", "--out", str(run), "--force", *SHORT])
        assert res.exit_code == 2 and f"in use by pid {proc.pid}" in res.output
    finally:
        proc.kill()
        proc.wait()


def test_sigterm_exits_143_and_records_the_stop(tmp_path: Path) -> None:
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": SRC, "OPENBLAS_NUM_THREADS": "1"}
    long = ["--set", "experiments.lissajous.periods=40"]
    proc = subprocess.Popen(
        [*CMD, "lissajous", "--out", str(run), *long],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (run / "manifest.jsonl").is_file() and read_manifest(run / "manifest.jsonl"):
            break
        time.sleep(0.05)
    time.sleep(1.0)  # inside the experiment
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "error: terminated" in err
    last = read_manifest(run / "manifest.jsonl")[-1]
    assert last["event"] == "stopped" and last["cause"] == "terminated"


# -- property-based: random trees, force/resume, concurrent openers ---------------------------

NAMES = st.sampled_from(["a", "b", "figures", "metrics.json", "config.yaml", "x.png", "sub"])
TREES = st.dictionaries(
    st.lists(NAMES, min_size=1, max_size=3).map("/".join), st.binary(max_size=8), max_size=6
)
OPENS = st.lists(
    st.fixed_dictionaries({"force": st.booleans(), "resume": st.booleans()}),
    min_size=1,
    max_size=3,
)
WRITES = ("metrics.json", "figures/x.png", "sub/config.yaml", "a")


def plant(root: Path, tree: dict[str, bytes]) -> dict[str, bytes]:
    """Write the user's files (skipping paths that clash with an earlier file); returns them."""
    planted: dict[str, bytes] = {}
    for rel, data in tree.items():
        p = root / rel
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            if p.exists():
                continue
            p.write_bytes(data)
        except (FileExistsError, NotADirectoryError, IsADirectoryError):
            continue
        planted[rel] = data
    return planted


def writer(root: Path, kw: dict[str, bool], holders: Any, peak: Any) -> None:
    """Open the run, note how many writers hold it, write softarm's files, close."""
    try:
        s = open_run(root, command=["prop"], **kw)
    except RunDirError:
        return
    with s:
        with holders.get_lock():
            holders.value += 1
            peak.value = max(peak.value, holders.value)
        for rel in WRITES:
            try:
                s.write_bytes(rel, b"softarm")
            except (RunDirError, OSError):
                pass  # a user's file or directory is in the way: refused, never replaced
        time.sleep(0.005)
        with holders.get_lock():
            holders.value -= 1
        s.complete()


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(tree=TREES, prior=st.sampled_from(["none", "marker", "run"]), opens=OPENS)
def test_no_user_file_is_ever_removed_or_changed(
    tmp_path: Path, tree: dict[str, bytes], prior: str, opens: list[dict[str, bool]]
) -> None:
    root = tmp_path / f"t{time.monotonic_ns()}"
    root.mkdir()
    if prior != "none":
        with open_run(root, command=["before"]) as s:
            if prior == "run":
                for rel in WRITES:
                    s.write_bytes(rel, b"old")
            s.complete()
    user = plant(root, tree)
    ctx = mp.get_context("fork")
    holders, peak = ctx.Value("i", 0), ctx.Value("i", 0)
    procs = [ctx.Process(target=writer, args=(root, kw, holders, peak)) for kw in opens * 2]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
        assert p.exitcode == 0
    after = snapshot(root)
    for rel, data in user.items():
        assert after.get(rel) == data, rel
    assert 0 <= peak.value <= 1


@settings(max_examples=4, deadline=None, suppress_health_check=list(HealthCheck))
@given(tree=TREES, prior=st.booleans())
def test_cli_force_keeps_every_user_file(
    tmp_path: Path, tree: dict[str, bytes], prior: bool
) -> None:
    root = tmp_path / f"c{time.monotonic_ns()}"
    if prior:
        res = runner.invoke(app, ["lissajous", "--out", str(root), *SHORT])
        assert res.exit_code == 0, res.output
    else:
        root.mkdir()
    user = plant(root, tree)
    res = runner.invoke(app, ["lissajous", "--out", str(root), "--force", *SHORT])
    after = snapshot(root)
    for rel, data in user.items():
        assert after.get(rel) == data, rel
    ok = prior or not user
    assert res.exit_code in ((0, 2) if ok else (2,)), res.output
