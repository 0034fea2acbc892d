"""``softarm pick-and-place``: SIGKILL during the trials, then ``--resume`` (no trial lost or
duplicated, the completed ones untouched, the final count right)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

# shortened learning (1 update per phase, no joint update, no iteration-0 trials): the run reaches
# its trials stage in about 15 s; the trials themselves are what the test is about
FAST = [
    "--set", "learning.iterations=1", "--set", "learning.repeats=2",
    "--set", "learning.settle_s=0.3", "--set", "learning.preroll_s=0.4",
    "--set", "experiments.tracking.hold_after_s=0.4",
    "--set", "pick_and_place.iteration0_trials=0", "--iterations", "0", "--override-certificate",
]  # fmt: skip


def _model(path: Path) -> Path:
    """Plausible identified model file (a parameter sheet, not the twin's internals)."""
    ax = AxisModel(
        eta=ParamPolynomial((8.5,)),
        T=ParamPolynomial((0.01,)),
        d=ParamPolynomial((0.1,)),
        k=ParamPolynomial((-1.0, 10.0)),
    )
    LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax).save(path)
    return path


def _complete_lines(path: Path) -> list[dict[str, Any]]:
    """Records of the complete lines (a line torn by the kill is not a completed trial)."""
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().split("\n"):
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


@pytest.mark.slow
def test_sigkill_during_trials_then_resume(tmp_path: Path) -> None:
    model = _model(tmp_path / "model.json")
    out = tmp_path / "run"
    n_trials, k = 60, 5
    cmd = [sys.executable, "-c", "from softarm.cli import app; app()", "pick-and-place",
           "--model", str(model), "--out", str(out), "--trials", str(n_trials), *FAST]  # fmt: skip
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    man = out / "trials" / "manifest.jsonl"
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 180
    while len(_complete_lines(man)) < k and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _complete_lines(man)
    assert k <= len(before) < n_trials, "the kill must land in the middle of the trials"
    assert [r["trial"] for r in before] == list(range(len(before)))
    assert not (out / "metrics.json").exists()
    res = subprocess.run([*cmd, "--resume"], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "trials done before" not in res.stdout  # the trials stage was resumed, not skipped
    after = _complete_lines(man)
    assert [r["trial"] for r in after] == list(range(n_trials))  # each trial exactly once
    assert after[: len(before)] == before  # the completed trials untouched
    assert len(man.read_text().splitlines()) == n_trials  # no torn or extra line left
    m = json.loads((out / "metrics.json").read_text())
    assert m["trials"] == n_trials
    assert m["successes"] + sum(m["failures"].values()) == n_trials
    assert m["successes"] == sum(1 for r in after if r["success"])
