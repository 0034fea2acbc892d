"""Benchmark: the return in the full pick-and-place cycle, default against the return settings.

    .venv/bin/python benchmarks/return_cycle.py --out DIR [--seeds 0,1,2] [--trials 50]
        [--jobs 2] [--results benchmarks/results/return_cycle.json]

Runs ``softarm pick-and-place --trials T --seed S`` for every seed twice: with the default
configuration, and with ``examples/return_stiffness.yaml`` (the identification range widened to
1.0–1.6 bar, the approach at 1.2 bar, p̄ raised through the return and held by a raise chosen
on the arm among 0, 0.3 and 0.5 bar, the per-trial gain normalisation, 45° over the grid;
docs/constrained_ilc.md). From each run's
``metrics.json`` it records the successes, the return's max error (phases ``return`` +
``return_hold``) worst and mean over the successful trials, how many of those are within the
line (max α ≤ 1.5°, β ≤ 1.0°), the ejection window's (E) worst and mean [deg], and the
commanded setpoints against the pressure limit (highest, and the samples the clip cut) and the
highest measured bellows pressure, over the joint iterations and the trials. This script only
measures; the pipeline runs are the CLI's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"default": None, "return_stiffness": ROOT / "examples" / "return_stiffness.yaml"}
#: issue 16's line for the return after learning: max error per axis [deg]
LINE_DEG = {"alpha": 1.5, "beta": 1.0}
KEYS = (
    "return_max_error_deg",
    "return_max_error_deg_mean",
    "eject_max_error_deg",
    "eject_max_error_deg_mean",
)


def _run(out: Path, name: str, config: Path | None, seed: int, trials: int) -> dict[str, Any]:
    run = out / f"{name}_s{seed}"
    cli = Path(sys.executable).with_name("softarm")  # the console script of this environment
    cmd = [str(cli), "pick-and-place", "--trials", str(trials)]
    cmd += ["--seed", str(seed), "--out", str(run)]
    if config is not None:
        cmd += ["--config", str(config)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    m = json.loads((run / "metrics.json").read_text())
    row = {"config": name, "seed": seed, "successes": m["successes"], "trials": m["trials"]}
    row.update({k: m[k] for k in KEYS})
    row["pressure"] = m.get("pressure")  # setpoints, the clip's cuts, measured, every cycle
    recs = [json.loads(x) for x in (run / "trials" / "manifest.jsonl").read_text().splitlines()]
    ret = [r["return_max_error_deg"] for r in recs if r.get("success")]
    row["return_within_line"] = sum(
        e["alpha"] <= LINE_DEG["alpha"] and e["beta"] <= LINE_DEG["beta"] for e in ret
    )
    print(json.dumps(row), flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="directory for the runs")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--results", type=Path, default=ROOT / "benchmarks/results/return_cycle.json")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    jobs = [(n, c, s) for s in seeds for n, c in CONFIGS.items()]
    with ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(lambda j: _run(args.out, *j, args.trials), jobs))
    doc = {
        "command": "python benchmarks/return_cycle.py --out DIR "
        f"--seeds {args.seeds} --trials {args.trials}",
        "configs": {n: None if c is None else str(c.relative_to(ROOT)) for n, c in CONFIGS.items()},
        "runs": rows,
    }
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.results}")


if __name__ == "__main__":
    main()
