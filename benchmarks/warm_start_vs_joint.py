"""Benchmark: trials after the warm start alone against trials after joint learning (issue 16).

    .venv/bin/python benchmarks/warm_start_vs_joint.py RUN [RUN ...] [--trials 30]
        [--out campaigns/results/robustness/warm_start_vs_joint.json]

Each RUN is a finished pick-and-place run (e.g. ``runs/campaign-robustness/cells/relearn/
gain-30/seed1``, its own ``config.yaml``, ``provenance.json`` seed and identified model). The
script runs ``--trials`` consecutive cycles with the run's warm-start correction
(``joint/warm_start_correction.json``: the phases learnt alone, blended, before any joint
iteration) into ``RUN/warm_start_trials/``, on the same twin seed and the same trial indices
as the run's own trials with the learnt correction, so both are judged on the same disturbance
draws; then writes per run the successes and causes of both. Trials already in the manifest are
kept (rerunning extends or reuses them). This script only measures.
"""

from __future__ import annotations

import os

# single-threaded BLAS (see benchmarks/ilc_solvers.py): the machine has two shared cores
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

KIND = "warm_start_trials"


def _counts(records: list[dict[str, Any]]) -> dict[str, Any]:
    causes: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            causes[str(r["cause"])] = causes.get(str(r["cause"]), 0) + 1
    return {"trials": len(records), "successes": len(records) - sum(causes.values()), **causes}


def warm_start_trials(run: Path, n: int) -> list[dict[str, Any]]:
    """``n`` cycles of ``run``'s arm with its warm-start correction (resumable)."""
    import numpy as np

    from softarm import pipeline
    from softarm.model.params import AXES
    from softarm.pipeline.cycle_trial import cycle_trial
    from softarm.pipeline.mass_calibration import load_calibration
    from softarm.sim.cell import TwinCell
    from softarm.simconfig import load_config
    from softarm.tasks import pick_and_place_run as pr

    sim = load_config(run / "config.yaml")
    cfg = sim.stack()
    seed = int(json.loads((run / "provenance.json").read_text())["seed"])
    model = pipeline.load_model(run / "identify" / "model.json")
    cycle = pipeline.build_cycle(cfg, model)
    warm = json.loads((run / "joint" / "warm_start_correction.json").read_text())
    corr = {a: np.asarray(warm[a], dtype=float) for a in AXES}
    cell = TwinCell(sim, seed=seed)
    trial = cycle_trial(
        cfg, cell, model, cycle, cell.backend(with_object=True),
        mass_calibration=load_calibration(run),
    )  # fmt: skip
    manifest = run / KIND / "manifest.jsonl"
    return pr.trials_stage(manifest, trial, corr, n, pr.TRIAL_INDEX)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument(
        "--out", type=Path, default=Path("campaigns/results/robustness/warm_start_vs_joint.json")
    )
    args = ap.parse_args()
    from softarm.results import read_manifest

    rows = []
    for run in args.runs:
        warm = warm_start_trials(run, args.trials)
        learnt = [r for r in read_manifest(run / "trials" / "manifest.jsonl") if "trial" in r]
        joint = json.loads((run / "joint" / "metrics.json").read_text())
        row = {
            "run": "/".join(run.parts[-3:]),
            "warm_start": _counts(warm[: args.trials]),
            "joint_learning": _counts(learnt[: args.trials]),
            "joint_iterations": joint["iterations"],
            "best_iteration": None if joint["best_trial"] is None else joint["best_trial"] - 1,
            "reverts": joint["reverts"],
        }
        rows.append(row)
        print(row, flush=True)
    result = {
        "description": "trials with the warm-start correction vs the joint learning's (issue "
        "16); same twin seed and trial indices; see the script's docstring",
        "command": f"python benchmarks/warm_start_vs_joint.py RUN ... --trials {args.trials}",
        "runs": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
