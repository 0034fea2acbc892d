"""Benchmark: the shortest pick-and-place cycle that keeps 100 % success on the twin.

Run from the repository root::

    .venv/bin/python benchmarks/pick_and_place_cycle_sweep.py [--out runs/cycle_sweep]
        [--cycles 2.78,2.5,2.2,2.0,1.8,1.6,1.4] [--trials 200] [--resume]

The first cycle time is the full default pipeline (identification, phases learnt alone, warm
start, 33 joint iterations, trials), ``softarm pick-and-place --cycle-s 2.78``. Every further
cycle time X is the same cycle time-scaled to X s (every phase but the ejection pulse), relearnt
jointly starting from the correction of the nearest cycle time already learnt, resampled phase by
phase onto the new cycle::

    softarm pick-and-place --cycle-s X --model BASE/identify/model.json
        --warm-start-from NEAREST --set pick_and_place.iteration0_trials=0 --trials N

The sweep stops after the first cycle time with a failed trial (``--keep-going`` runs all, as
for the committed result: at 2.78 s the twin already shows rare tray collisions).
Results: ``benchmarks/results/pick_and_place_cycle_sweep.json`` (per cycle time: successes,
failures by cause, (E) errors, joint iterations used and their error). Beside the shortest cycle
with every trial successful it records the minimum-time bound the valves allow
(:func:`softarm.tasks.min_cycle.cycle_bound` on the first point's identified model and
configuration: its valve-bounded phases and the task's fixed parts; per point, the bound with that
point's time-scaled seal dwell). This script only measures.
"""

from __future__ import annotations

import os

# single-threaded BLAS (see benchmarks/ilc_solvers.py): the machine has two shared cores
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

RESULT = Path("benchmarks/results/pick_and_place_cycle_sweep.json")


def _softarm() -> list[str]:
    exe = Path(sys.executable).with_name("softarm")
    found = str(exe) if exe.is_file() else shutil.which("softarm")
    if found is None:
        return [sys.executable, "-c", "from softarm.cli import app; app()"]
    return [found]


def _run_dir(root: Path, cycle_s: float) -> Path:
    return root / f"cycle_{cycle_s:.2f}"


def command(root: Path, cycle_s: float, trials: int, base: Path | None, src: Path | None) -> list:
    """The ``softarm pick-and-place`` arguments of one point of the sweep."""
    args = ["pick-and-place", "--cycle-s", f"{cycle_s:g}", "--trials", str(trials)]
    args += ["--out", str(_run_dir(root, cycle_s))]
    if base is not None and src is not None:
        args += ["--model", str(base / "identify" / "model.json"), "--warm-start-from", str(src)]
        args += ["--set", "pick_and_place.iteration0_trials=0"]
    return args


def summary(run: Path, src: Path | None) -> dict[str, Any]:
    """One row of the result from ``RUN/metrics.json`` and ``RUN/joint/metrics.json``."""
    m = json.loads((run / "metrics.json").read_text())
    j = json.loads((run / "joint" / "metrics.json").read_text())
    lr = m["learning"]
    recs = [json.loads(x) for x in (run / "trials" / "manifest.jsonl").read_text().splitlines()]
    return {
        "cycle_time_s": m["cycle_time_s"],
        "trials": m["trials"],
        "successes": m["successes"],
        "success_rate": m["successes"] / m["trials"] if m["trials"] else None,
        "failures": m["failures"],
        "failed_trials": [r["trial"] for r in recs if "trial" in r and not r["success"]],
        "eject_max_error_deg_worst": m["eject_max_error_deg"],
        "eject_max_error_deg_mean": m["eject_max_error_deg_mean"],
        "post_eject_max_error_deg_worst": m["post_eject_max_error_deg"],
        "joint_iterations": lr["iterations"],
        "joint_best_iteration": j["best_trial"],
        "joint_failed_iterations": sum(1 for s in lr["success"] if not s),
        "joint_start_success": lr["success"][0] if lr["success"] else None,
        "joint_rms_error_deg_first_last": {
            a: [v[0], v[-1]] for a, v in lr["rms_error_deg"].items()
        },
        "joint_max_error_deg_first_last": {
            a: [v[0], v[-1]] for a, v in lr["max_error_deg"].items()
        },
        "started_from": "phases warm start" if src is None else f"{src.name} (resampled)",
        "pipeline_seconds": m["pipeline_seconds"],
    }


def bound(run: Path, model: Path) -> dict[str, Any]:
    """The valves' bound of the cycle for ``RUN/config.yaml`` on the identified ``model``."""
    from softarm.config import load_stack_config
    from softarm.model.lpv import LPVModel
    from softarm.tasks.min_cycle import cycle_bound

    cfg = load_stack_config(run / "config.yaml", other_sections=("twin",))
    return cycle_bound(cfg, LPVModel.load(model)).to_dict()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/cycle_sweep"))
    ap.add_argument("--cycles", default="2.78,2.5,2.2,2.0,1.8,1.6,1.4,1.2")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--resume", action="store_true", help="reuse completed points")
    ap.add_argument("--keep-going", action="store_true", help="do not stop at the first failure")
    ap.add_argument("--json", type=Path, default=RESULT)
    ap.add_argument("--note", default="", help="recorded in the JSON (e.g. which points resumed)")
    a = ap.parse_args()
    cycles = [float(c) for c in a.cycles.split(",")]
    a.out.mkdir(parents=True, exist_ok=True)
    base = _run_dir(a.out, cycles[0])
    learnt: list[float] = []
    rows: list[dict[str, Any]] = []
    commands: list[str] = []
    for c in cycles:
        src = None
        if learnt:
            src = _run_dir(a.out, min(learnt, key=lambda x: abs(x - c)))
        args = command(a.out, c, a.trials, base if src else None, src)
        run = _run_dir(a.out, c)
        commands.append("softarm " + " ".join(args))
        if not (a.resume and (run / "metrics.json").is_file()):
            extra = ["--force"] if run.exists() else []
            print("+ softarm", " ".join(args), flush=True)
            res = subprocess.run([*_softarm(), *args, *extra], check=False)
            if res.returncode != 0:
                rows.append({"cycle_time_s": c, "error": f"exit code {res.returncode}"})
                break
        row = summary(run, src)
        row["min_time_bound_s"] = bound(run, base / "identify" / "model.json")["cycle_s"]
        rows.append(row)
        learnt.append(c)
        print(f"  {c:.2f} s: {row['successes']}/{row['trials']} {row['failures']}", flush=True)
        if row["successes"] < row["trials"] and not a.keep_going:
            break
    full = [r for r in rows if r.get("trials") and r["successes"] == r["trials"]]
    valves = bound(base, base / "identify" / "model.json") if rows and "trials" in rows[0] else {}
    out = {
        "benchmark": "pick-and-place cycle-time sweep on the twin (seed 0, default config)",
        "command": (
            f"OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/pick_and_place_cycle_sweep.py "
            f"--out {a.out} --cycles {a.cycles} --trials {a.trials}"
            + (" --keep-going" if a.keep_going else "")
        ),
        "point_commands": commands,
        "method": (
            "each cycle time: the default cycle time-scaled (all phases but the 0.06 s ejection), "
            "joint learning (33 iterations, the object on the twin) starting from the learnt "
            "correction of the nearest cycle time already learnt, resampled phase by phase "
            "(softarm.tasks.cycle.resample); then N consecutive trials judged by the twin"
        ),
        "shortest_cycle_s_all_successful": min(r["cycle_time_s"] for r in full) if full else None,
        "minimum_cycle_bound_s": valves.get("cycle_s"),
        "minimum_cycle_bound": {
            **valves,
            "what": (
                "lower bound of the period from the arm description and the identified model "
                "(softarm.tasks.min_cycle, docs/min_time.md): bounded by the valves - the p-bar "
                "ramps of the approach and retract at the fill and vent rates, the carry (with "
                "the object) and the return as rest-to-rest moves of the identified model with "
                "every bellows' rate, pressure and dp limits; fixed by the task - the adhere "
                "dwell (seal) and the ejection pulse, at the default time scale"
            ),
        },
        "points": rows,
    }
    if a.note:
        out["note"] = a.note
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.json}; shortest cycle with all trials successful: "
          f"{out['shortest_cycle_s_all_successful']} s; the valves' bound "
          f"{out['minimum_cycle_bound_s']} s")  # fmt: skip


if __name__ == "__main__":
    main()
