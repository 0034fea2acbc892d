"""Benchmark: objects of unknown mass (issue 13, docs/mass_estimation.md).

Run from the repository root (CPU-heavy: two full pipelines; ``nice -n 5`` on a shared machine)::

    .venv/bin/python benchmarks/unknown_mass.py [--out runs/unknown_mass] [--jobs 2] [--resume]

Runs, all with seed 0:

* ``range``: the full pipeline with the twin drawing each object's mass uniformly from
  0.05-0.35 kg (``twin.scene.object_mass_range_kg``) and the stack told only that range
  (``pick_and_place.object_mass_prior_kg``), then 100 consecutive trials::

      softarm pick-and-place --trials 100 --out OUT/range
          --set 'twin.scene.object_mass_range_kg=[0.05,0.35]'
          --set 'pick_and_place.object_mass_prior_kg=[0.05,0.35]'

* ``fixed_0.1``, ``fixed_0.3``: 50 consecutive trials each with a fixed true mass, the stack
  again told only the range, from the state the ``range`` run learnt (its identified model,
  estimator calibration and learnt correction: one learning for every object, no retuning), into
  ``OUT/range/trials_fixed_<m>/manifest.jsonl``;
* ``default``: the paper's default (0.2 kg, known), ``softarm pick-and-place --trials 50``.

Results: ``benchmarks/results/unknown_mass.json``: per run the successes, failures by cause,
the worst ejection error, the share of trials whose estimate at the start of the ejection is
within max(10 %, 15 g) of the truth, the time to converge after the seal, and one row per trial
(true mass, estimate, error, convergence time, success, cause). This script only measures.
"""

from __future__ import annotations

import os

# single-threaded BLAS (see benchmarks/ilc_solvers.py): the machine has two shared cores
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

RESULT = Path("benchmarks/results/unknown_mass.json")
RANGE = "[0.05,0.35]"
PRIOR = f"pick_and_place.object_mass_prior_kg={RANGE}"
FIXED_KG = (0.1, 0.3)
FIXED_TRIALS = 50


def pipeline_args(name: str, out: Path, resume: bool) -> list[str]:
    """The ``softarm pick-and-place`` arguments of the pipeline run ``name``."""
    args = ["pick-and-place", "--out", str(out / name)]
    if name == "range":
        args += ["--trials", "100", "--set", f"twin.scene.object_mass_range_kg={RANGE}"]
        args += ["--set", PRIOR]
    else:
        args += ["--trials", "50"]
    return args + (["--resume"] if resume and (out / name).exists() else [])


def run_pipelines(out: Path, jobs: int, resume: bool) -> None:
    """Both pipelines, ``jobs`` at a time, each logging to ``OUT/<name>.log``."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-c", "from softarm.cli import app; app()"]
    pending = ["range", "default"]
    running: list[tuple[str, subprocess.Popen[bytes]]] = []
    while pending or running:
        while pending and len(running) < jobs:
            name = pending.pop(0)
            log = (out / f"{name}.log").open("wb")
            running.append(
                (
                    name,
                    subprocess.Popen(
                        cmd + pipeline_args(name, out, resume), stdout=log, stderr=subprocess.STDOUT
                    ),
                )
            )
        name, proc = running.pop(0)
        if proc.wait() != 0:
            raise SystemExit(f"{name}: softarm pick-and-place failed (see {out / name}.log)")


def run_fixed(out: Path, mass_kg: float) -> Path:
    """50 trials with the true mass ``mass_kg`` from the ``range`` run's learnt state."""
    from softarm.pipeline.identify import load_model
    from softarm.pipeline.pick_and_place import build_cycle, run_trials
    from softarm.sim.cell import TwinCell
    from softarm.simconfig import load_config

    run_dir = out / "range"
    sim = load_config(overrides=[f"twin.scene.object_mass_kg={mass_kg}", PRIOR])
    cfg = sim.stack()
    model = load_model(run_dir / "identify" / "model.json")
    cycle = build_cycle(cfg, model)
    kind = f"trials_fixed_{mass_kg:g}"
    run_trials(cfg, TwinCell(sim, seed=0), model, cycle, run_dir, kind, FIXED_TRIALS)
    return run_dir / kind / "manifest.jsonl"


def _records(manifest: Path) -> list[dict[str, Any]]:
    lines = manifest.read_text().splitlines() if manifest.is_file() else []
    return [r for r in (json.loads(x) for x in lines if x.strip()) if "trial" in r]


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Successes, causes, worst (E) error over the successful trials, the mass estimate."""
    from softarm.report.mass import mass_rows, summary

    fails: dict[str, int] = {}
    for r in records:
        if not r.get("success"):
            fails[str(r.get("cause"))] = fails.get(str(r.get("cause")), 0) + 1
    ok = [r for r in records if r.get("success")]
    worst = {
        a: max((r["eject_max_error_deg"][a] for r in ok), default=None) for a in ("alpha", "beta")
    }
    rows = mass_rows(records)
    return {
        "trials": len(records),
        "successes": len(ok),
        "failures": fails,
        "eject_max_error_deg": worst,
        "mass_estimate": summary(rows),
        "per_trial": [
            {k: (round(v, 5) if isinstance(v, float) else v) for k, v in row.items()}
            for row in rows
        ],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/unknown_mass"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args()
    run_pipelines(args.out, args.jobs, args.resume)
    fixed = {f"fixed_{m:g}": run_fixed(args.out, m) for m in FIXED_KG}
    result: dict[str, Any] = {
        "description": "objects of unknown mass (issue 13); seed 0; see the script's docstring",
        "commands": {
            "range": "softarm " + " ".join(pipeline_args("range", Path("OUT"), False)),
            "default": "softarm " + " ".join(pipeline_args("default", Path("OUT"), False)),
            "fixed": f"{FIXED_TRIALS} trials per fixed mass from OUT/range's learnt state, "
            f"stack told {PRIOR}",
        },
        "tolerance": "estimate at the start of the ejection within max(10 %, 15 g) of the truth",
        "range": summarise(_records(args.out / "range" / "trials" / "manifest.jsonl")),
        **{k: summarise(_records(p)) for k, p in fixed.items()},
        "default": summarise(_records(args.out / "default" / "trials" / "manifest.jsonl")),
    }
    for name in ("range", "default"):
        m = json.loads((args.out / name / "metrics.json").read_text())
        result[name]["pipeline_seconds"] = m.get("pipeline_seconds")
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=1) + "\n")
    for k in ("range", *fixed, "default"):
        r = result[k]
        print(f"{k}: {r['successes']}/{r['trials']} {r['failures']} (E) {r['eject_max_error_deg']}")


if __name__ == "__main__":
    main()
