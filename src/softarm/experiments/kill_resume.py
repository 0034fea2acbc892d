"""The SIGKILL row of the fault matrix: a learning process killed and resumed.

:func:`sigkill_resume_check` runs this module as a child process (``python -m
softarm.experiments.kill_resume RUN_DIR N_TRIALS DELAY_S``): a learning run with a cheap
deterministic trial, killed with SIGKILL at several points and resumed each time.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _child(run_dir: str, n_trials: int, delay_s: float) -> None:
    """A learning run with a cheap deterministic trial (the process the SIGKILL row kills)."""
    from softarm.ilc import (
        AxisProblem,
        DriverConfig,
        ILCWeights,
        LearningDriver,
        NormOptimalILC,
        TrialOutcome,
        certify,
        closed_loop_example,
        lifted_matrix,
    )

    n, dt = 60, 0.02
    nominal = closed_loop_example(20.0, 0.02, dt, "nominal")
    true = closed_loop_example(24.0, 0.026, dt, "true")
    w = ILCWeights.create(n, dt, 1.0, 1e-2, 1e-5)
    solver = NormOptimalILC.from_system(nominal, w)
    q, l_ = solver.learning_matrices()
    cert = certify(q, l_, {"true": true})
    r = np.radians(30.0) * np.sin(np.linspace(0, np.pi, n + 1)) ** 2
    p_true = lifted_matrix(true, n)

    def trial(corr: dict[str, np.ndarray], index: int) -> TrialOutcome:
        time.sleep(delay_s)
        return TrialOutcome({"alpha": p_true @ (corr["alpha"] + r[:n])})

    drv = LearningDriver(
        {"alpha": AxisProblem(r[1:], solver)},
        trial,
        run_dir,
        DriverConfig(n_trials=n_trials, correction_bound=1.0),
        {"alpha": cert},
        resume=True,
    )
    drv.run()


def _lines(manifest: Path) -> int:
    return len(manifest.read_text().splitlines()) if manifest.exists() else 0


def _kill_after(cmd: list[str], manifest: Path, point: int, rnd: random.Random) -> int:
    """Start the child, SIGKILL it once the manifest holds ``point`` lines (plus a random delay
    of up to one trial); returns the complete lines at the kill."""
    proc = subprocess.Popen([*cmd, "0.05"], env={**os.environ})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _lines(manifest) < point:
        time.sleep(0.005)
    time.sleep(rnd.uniform(0.0, 0.05))  # anywhere within the next trial
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    return _lines(manifest)


def sigkill_resume_check(
    n_trials: int = 16, kill_points: tuple[int, ...] = (2, 5, 9, 13)
) -> tuple[int, int, str]:
    """Kill a learning process with SIGKILL at several points and resume after each kill.

    Each kill comes after at least that many complete manifest lines, plus a random delay of
    up to one trial. A last run without delay completes the learning.

    Returns
    -------
    lost, duplicated : int
        Trials missing from, and trials repeated in, the final manifest.
    detail : str
        The observed reaction, for the matrix.
    """
    rnd = random.Random(1)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "learn"
        cmd = [sys.executable, "-m", "softarm.experiments.kill_resume", str(run_dir), str(n_trials)]
        manifest = run_dir / "manifest.jsonl"
        kills = [_kill_after(cmd, manifest, point, rnd) for point in kill_points]
        subprocess.run([*cmd, "0.0"], check=True, timeout=120)
        lines = [json.loads(x) for x in manifest.read_text().splitlines()]
        idx = [int(rec.get("trial", rec.get("index", -1))) for rec in lines]
        lost = len(set(range(1, n_trials + 1)) - set(idx))
        dup = len(idx) - len(set(idx))
        detail = (
            f"killed {len(kills)} times (after {kills} complete trials); manifest {len(idx)} "
            f"lines, {lost} lost, {dup} duplicated"
        )
        return lost, dup, detail


if __name__ == "__main__":  # child process of the SIGKILL row
    _child(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]))
