"""Benchmark: elongation feedback (R closed on p̄ during the pick) against the feed-forward ramp.

Run from the repository root, after a default run ``BASE`` (``softarm pick-and-place --out
BASE``, which identifies the model and learns the cycle)::

    .venv/bin/python benchmarks/elongation_feedback.py --base BASE [--out runs/elongation]
        [--trials 20] [--variants nominal,short3mm,gain-30,gain+30] [--resume]

Each variant of the twin (an arm that differs from its description: ``short3mm`` R0 3 mm
shorter than ``arm.radius_m``, ``gain±30`` the elongation per bar ±30 % of
``arm.elongation_m_per_bar``) runs the same trials twice, with
``pick_and_place.elongation.mode`` ``feedforward`` (the paper's ramp) and ``feedback`` (also
with ``max_raise_bar=0``, p̄ held inside the arm's range: ``feedback_in_range``)::

    softarm pick-and-place --model BASE/identify/model.json --warm-start-from BASE
        --iterations 0 --set pick_and_place.iteration0_trials=0 --trials N
        --set twin.mechanics.... --set pick_and_place.elongation.mode=MODE

i.e. BASE's identified model and learnt correction, no relearning (both modes alike), so the
difference is the pick alone. Per run: successes and causes, the measured seal rate and the
elongation record of every trial (:mod:`softarm.tasks.elongation_record`: R tracking in free
space, reach, seal delay, δp̄). Results: ``benchmarks/results/elongation_feedback.json``. This
script only measures.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

RESULT = Path("benchmarks/results/elongation_feedback.json")
#: twin keys of each variant (the arm description stays the default one)
VARIANTS: dict[str, list[str]] = {
    "nominal": [],
    "short3mm": ["twin.mechanics.radius_m=0.3449"],
    "gain-30": ["twin.mechanics.axial_gain_m_per_bar=0.021"],
    "gain+30": ["twin.mechanics.axial_gain_m_per_bar=0.039"],
}
#: the pick of each run: the paper's ramp; R feedback with p̄ up to 0.2 bar above the arm's range
#: (the default max_raise_bar); R feedback held inside the arm's p̄ range
MODES: dict[str, list[str]] = {
    "feedforward": ["pick_and_place.elongation.mode=feedforward"],
    "feedback": ["pick_and_place.elongation.mode=feedback"],
    "feedback_in_range": [
        "pick_and_place.elongation.mode=feedback",
        "pick_and_place.elongation.max_raise_bar=0",
    ],
}
RECORD_KEYS = (
    "approach_rms_mm",
    "reach_max_mm",
    "reach_short_mm",
    "seal_delay_s",
    "dpbar_max_bar",
    "slope_id_mm_per_bar",
    "r_lo_id_mm",
)


def _softarm() -> list[str]:
    exe = Path(sys.executable).with_name("softarm")
    found = str(exe) if exe.is_file() else shutil.which("softarm")
    return [found] if found else [sys.executable, "-c", "from softarm.cli import app; app()"]


def command(base: Path, run: Path, variant: str, mode: str, trials: int) -> list[str]:
    """The ``softarm pick-and-place`` arguments of one run."""
    args = ["pick-and-place", "--model", str(base / "identify" / "model.json")]
    args += ["--warm-start-from", str(base), "--iterations", "0", "--trials", str(trials)]
    args += ["--set", "pick_and_place.iteration0_trials=0", "--out", str(run)]
    for kv in [*VARIANTS[variant], *MODES[mode]]:
        args += ["--set", kv]
    return args


def _stats(values: list[float | None]) -> dict[str, Any]:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"n": 0}
    return {"n": len(v), "mean": sum(v) / len(v), "min": min(v), "max": max(v)}


def summary(run: Path) -> dict[str, Any]:
    """One run's row from its trial manifest."""
    recs = [json.loads(x) for x in (run / "trials" / "manifest.jsonl").read_text().splitlines()]
    recs = [r for r in recs if "trial" in r]
    causes: dict[str, int] = {}
    for r in recs:
        if not r["success"]:
            causes[str(r["cause"])] = causes.get(str(r["cause"]), 0) + 1
    el = [r.get("elongation") or {} for r in recs]
    ok = [r for r in recs if r["success"]]
    return {
        "trials": len(recs),
        "successes": len(ok),
        "failures": causes,
        "sealed": sum(1 for r in recs if r["measured"]["sealed"]),
        "elongation": {k: _stats([e.get(k) for e in el]) for k in RECORD_KEYS},
        "seal_max_error_deg_worst": {
            a: max((r["seal_max_error_deg"][a] for r in recs), default=None)
            for a in ("alpha", "beta")
        },
        "eject_max_error_deg_worst": {
            a: max((r["eject_max_error_deg"][a] for r in ok), default=None)
            for a in ("alpha", "beta")
        },
    }


def _scrub(text: str, base: Path, out: Path) -> str:
    """``text`` with the run folders named BASE and OUT (no machine's paths in the result)."""
    return text.replace(str(base), "BASE").replace(str(out), "OUT")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="a finished default run")
    ap.add_argument("--out", type=Path, default=Path("runs/elongation"))
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--resume", action="store_true", help="reuse completed runs")
    ap.add_argument("--json", type=Path, default=RESULT)
    a = ap.parse_args()
    rows: dict[str, dict[str, Any]] = {}
    commands: list[str] = []
    for variant in a.variants.split(","):
        for mode in a.modes.split(","):
            run = a.out / f"{variant}_{mode}"
            args = command(a.base, run, variant, mode, a.trials)
            commands.append(_scrub("softarm " + " ".join(args), a.base, a.out))
            if not (a.resume and (run / "metrics.json").is_file()):
                extra = ["--force"] if run.exists() else []
                print("+ softarm", " ".join(args), flush=True)
                subprocess.run([*_softarm(), *args, *extra], check=True)
            row = summary(run)
            rows.setdefault(variant, {})[mode] = row
            print(f"  {variant} {mode}: {row['successes']}/{row['trials']} "
                  f"sealed {row['sealed']} {row['failures']}", flush=True)  # fmt: skip
    out = {
        "benchmark": "elongation feedback vs the feed-forward p-bar ramp (twin, seed 0)",
        "command": (
            "OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/elongation_feedback.py "
            f"--base BASE --out OUT --trials {a.trials} --variants {a.variants} --modes {a.modes}"
        ),
        "run_commands": commands,
        "variants": {k: VARIANTS[k] for k in rows},
        "modes": {k: MODES[k] for k in a.modes.split(",")},
        "results": rows,
    }
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
