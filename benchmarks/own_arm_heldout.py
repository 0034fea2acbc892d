"""Held-out twin arms of issue 12: identify → track → learn (carry, 20 iterations) on each.

Each arm is the built-in twin (``--backend sim``) with ``twin.*`` overrides, and the stack is told
only what a user would state about it (``arm.*``: the bellows placement, the orientation, the p̄
range); the transport delay is never stated (estimated by the identification). Per arm the
script records the identification (quality, τ and σ_τ), the tracking RMS, and the learning:
the certificate's spectral radius ρ (or the reason it refused), the non-repetitive floor and
per axis

* ``first_iteration_within_1_5_floor``: the first iteration whose RMS error is ≤ 1.5 × the
  non-repetitive floor (None: not within the 20 iterations);
* ``final_over_floor``: RMS error of the last iteration ÷ floor; and
  ``converged_over_floor``: the learning's own figure (mean RMS over the floor repeats ÷ floor).

The floor is the learning's definition (``non_repetitive_floor_definition`` in the learn
metrics): the final correction repeated K times, per-sample std across them, RMS over the task.

Usage::

    nice -n 5 python benchmarks/own_arm_heldout.py [--arms a,b,...] [--out FILE] [--workdir DIR]

writes ``benchmarks/results/own_arm_heldout.json`` (merged with the arms already there, so the
arms can be run in separate processes). ``--workdir`` keeps each arm's learning directory
(``DIR/<arm>``: manifest with the lost-frame guard per trial, trials, certificate) instead of a
temporary one.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from softarm import pipeline
from softarm.backends.registry import make_cell
from softarm.model.params import AXES
from softarm.simconfig import load_config

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "own_arm_heldout.json"
ITERATIONS = 20
SEED = 0

ARMS: dict[str, dict[str, Any]] = {
    "a": {
        "label": "bellows at (0°, 100°, 230°)",
        "set": ["twin.mechanics.bellows_angles_deg=[0, 100, 230]",
                "arm.bellows_angles_deg=[0, 100, 230]"],
    },
    "b": {
        "label": "hanging",
        "set": ["twin.mechanics.orientation=hanging", "arm.orientation=hanging"],
    },
    "c": {"label": "line delay 0.1 s", "set": ["twin.pneumatics.line_delay_s=0.1"]},
    "d": {"label": "line delay 0.3 s", "set": ["twin.pneumatics.line_delay_s=0.3"]},
    "e": {"label": "line delay 0.6 s", "set": ["twin.pneumatics.line_delay_s=0.6"]},
    "f": {
        "label": "p̄ 0.2–0.4 bar",
        "set": ["arm.pbar_range_bar=[0.2, 0.4]", "twin.mechanics.axial_ref_pressure_bar=0.2"],
    },
}  # fmt: skip


def _learning_summary(m: dict[str, Any]) -> dict[str, Any]:
    floor = m["non_repetitive_floor_deg"]
    out: dict[str, Any] = {
        "spectral_radius": m["certificate"].get("spectral_radius"),
        "certificate": m["certificate"],
        "non_repetitive_floor_deg": floor,
        "rms_error_deg": m["rms_error_deg"],
        "converged_over_floor": m["converged_over_floor"],
        "first_iteration_within_1_5_floor": {},
        "final_over_floor": {},
    }
    for a in AXES:
        rms = m["rms_error_deg"][a]
        f = floor[a]
        hit = [i for i, r in enumerate(rms) if r is not None and f > 0 and r <= 1.5 * f]
        out["first_iteration_within_1_5_floor"][a] = hit[0] if hit else None
        last = next((r for r in reversed(rms) if r is not None), None)
        out["final_over_floor"][a] = last / f if (last is not None and f > 0) else None
    return out


def run_arm(key: str, workdir: Path) -> dict[str, Any]:
    """identify → track → learn carry on arm ``key``; every refusal is recorded, not raised."""
    spec = ARMS[key]
    sim = load_config(overrides=spec["set"])
    cfg = sim.stack()
    cell = make_cell("sim", sim, SEED, {})
    row: dict[str, Any] = {"label": spec["label"], "set": spec["set"]}
    t0 = time.perf_counter()
    try:
        ident = pipeline.identify(cfg, cell, SEED)
        model = ident.value
        q = ident.metrics["quality"]
        row["identify"] = {
            "quality": q["verdict"],
            "quality_reasons": q["reasons"],
            "transport_delay": ident.metrics.get("transport_delay"),
            "model_delay_s": model.transport_delay_s,
            "model_delay_std_s": model.transport_delay_std_s,
            "holdout_frf_max_rel_error": ident.metrics.get("holdout_frf_max_rel_error"),
        }
        tr = pipeline.track(cfg, cell, model, closed_loop_sine=False, seed=SEED)
        row["track"] = {k: tr.metrics[k] for k in ("rms_error_deg", "max_error_deg")
                        if k in tr.metrics}  # fmt: skip
        row["track"]["crossover_rad_s"] = tr.metrics.get("crossover_rad_s")
        row["track"]["stability"] = tr.metrics.get("stability")
        plt.close("all")
        (workdir / key).mkdir(parents=True, exist_ok=True)
        le = pipeline.learn_phase(cfg, cell, model, "carry", workdir / key, ITERATIONS)
        plt.close("all")
        row["learn"] = _learning_summary(le.metrics)
        row["outcome"] = "learned"
    except pipeline.UserError as exc:
        row["outcome"] = "refused"
        row["reason"] = str(exc)
    except pipeline.RunFailedError as exc:
        row["outcome"] = "failed"
        row["reason"] = str(exc)
    except Exception as exc:  # the table records what happened
        row["outcome"] = "error"
        row["reason"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc()
    if "reason" in row:  # no path of this machine in the committed table
        row["reason"] = row["reason"].replace(str(workdir), "<workdir>")
    row["wall_s"] = time.perf_counter() - t0
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default=",".join(ARMS), help="comma-separated keys of ARMS")
    ap.add_argument("--out", type=Path, default=RESULT)
    ap.add_argument("--workdir", type=Path, default=None, help="keep the learning runs here")
    args = ap.parse_args()
    keys = [k.strip() for k in args.arms.split(",") if k.strip()]
    for k in keys:
        if k not in ARMS:
            raise SystemExit(f"--arms: {k!r} is not one of {', '.join(ARMS)}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) if args.workdir is None else args.workdir
        for k in keys:
            row = run_arm(k, work)
            doc = json.loads(args.out.read_text()) if args.out.is_file() else {"arms": {}}
            doc["arms"][k] = row
            doc.update(
                benchmark="own_arm_heldout",
                iterations=ITERATIONS,
                seed=SEED,
                python=platform.python_version(),
                definitions={
                    "first_iteration_within_1_5_floor": "first iteration i (0: no correction) "
                    "with rms_error_deg[i] <= 1.5 x non_repetitive_floor_deg, per axis",
                    "final_over_floor": "rms_error_deg of the last iteration / floor",
                    "converged_over_floor": "learn metrics: mean RMS over the floor repeats "
                    "/ floor",
                },
            )
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(doc, indent=1, default=_jsonable) + "\n")
            lrn = row.get("learn", {})
            print(k, row["label"], row["outcome"], row.get("reason", ""),
                  lrn.get("spectral_radius"), lrn.get("first_iteration_within_1_5_floor"),
                  lrn.get("final_over_floor"), f"{row['wall_s']:.0f} s", flush=True)  # fmt: skip


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)


if __name__ == "__main__":
    main()
