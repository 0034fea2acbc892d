"""Benchmark: the pick at the contact on a shortened cycle, its ramps and dwell scaled as every
phase ("uniform", the old plan) or kept from the final hold's slack ("kept", the default).

Run from the repository root, after a cycle-time sweep ``SWEEP``
(``benchmarks/pick_and_place_cycle_sweep.py --out SWEEP``)::

    .venv/bin/python benchmarks/pick_contact.py --sweep SWEEP [--out runs/pick_contact]
        [--cycles 1.8,1.6] [--trials 60] [--resume]

Each cycle time X runs twice, relearnt jointly from the sweep's 2.0 s correction (resampled
phase by phase, as the sweep does) on the sweep's identified model, with the trials' signals::

    softarm pick-and-place --cycle-s X --model SWEEP/cycle_2.78/identify/model.json
        --warm-start-from SWEEP/cycle_2.00 --set pick_and_place.iteration0_trials=0
        --set pick_and_place.trial_signals=true [--set pick_and_place.pick_min_scale=0.21]

(``pick_min_scale`` 0.21, below any time scale of the sweep: the uniform plan). Per run, from
every trial's signals: the contact sample (the first at which the twin's radius exceeds its
object's face radius, ``twin.scene.object_face_radius_m``: the judge's ground truth, used here
to evaluate only), the tip's radial speed there [mm/s] (truth), the pick's error at the contact
e = SP − measured [deg] per axis and as a lateral distance :math:`R_{face}\\,|e|` [mm] (the
stack's own measurements), and the samples from the contact to the seal the stack measured
(``info/sealed``). Results: ``benchmarks/results/pick_contact.json``. This script only measures.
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

import numpy as np  # noqa: E402

RESULT = Path("benchmarks/results/pick_contact.json")
PLANS: dict[str, list[str]] = {"uniform": ["pick_and_place.pick_min_scale=0.21"], "kept": []}


def _softarm() -> list[str]:
    exe = Path(sys.executable).with_name("softarm")
    found = str(exe) if exe.is_file() else shutil.which("softarm")
    return [found] if found else [sys.executable, "-c", "from softarm.cli import app; app()"]


def command(sweep: Path, run: Path, cycle_s: float, plan: str, trials: int) -> list[str]:
    """The ``softarm pick-and-place`` arguments of one run."""
    args = ["pick-and-place", "--cycle-s", f"{cycle_s:g}", "--trials", str(trials)]
    args += ["--out", str(run), "--model", str(sweep / "cycle_2.78" / "identify" / "model.json")]
    args += ["--warm-start-from", str(sweep / "cycle_2.00")]
    for s in ["pick_and_place.iteration0_trials=0", "pick_and_place.trial_signals=true"]:
        args += ["--set", s]
    for s in PLANS[plan]:
        args += ["--set", s]
    return args


def _face_radius(run: Path) -> float:
    import yaml

    from softarm.twin.params import TwinParams

    cfg = yaml.safe_load((run / "config.yaml").read_text()) or {}
    face = ((cfg.get("twin") or {}).get("scene") or {}).get("object_face_radius_m")
    return float(face) if face is not None else TwinParams().scene.object_face_radius_m


def trial_contact(path: Path, face_m: float, dt_s: float) -> dict[str, Any] | None:
    """The contact of one trial's signals (see the module docstring); None without contact."""
    import h5py

    with h5py.File(path, "r") as f:
        r = np.asarray(f["truth/radius_m"], float)
        hit = np.nonzero(r > face_m)[0]
        if not hit.size or hit[0] == 0:
            return None
        n = int(hit[0])
        e = [math.degrees(f[f"info/sp_{a}_rad"][n] - f[f"measured/{a}_rad"][n]) for a in AXES]
        sealed = np.nonzero(np.asarray(f["info/sealed"], float) > 0)[0]
        trial = int(f.attrs["trial"])
    return {
        "trial": trial,
        "error_deg": e,
        "lateral_mm": 1e3 * face_m * math.radians(math.hypot(*e)),
        "speed_mm_s": 1e3 * (r[n] - r[n - 1]) / dt_s,
        "seal_after_samples": int(sealed[0] - n) if sealed.size else None,
    }


AXES = ("alpha", "beta")


def summary(run: Path) -> dict[str, Any]:
    """One run's row: successes, the plan's pick durations and the contact statistics."""
    from softarm.config import load_stack_config
    from softarm.tasks.cycle import cycle_timing, pick_scale

    m = json.loads((run / "metrics.json").read_text())
    cfg = load_stack_config(run / "config.yaml", other_sections=("twin",))
    dt = cfg.timing.outer_dt_s
    tm = cycle_timing(cfg.pick_and_place, dt)
    face = _face_radius(run)
    rows = [trial_contact(p, face, dt) for p in sorted((run / "trials" / "signals").glob("*.h5"))]
    ok = [r for r in rows if r is not None and all(math.isfinite(v) for v in r["error_deg"])]
    err = np.array([r["error_deg"] for r in ok])
    lat = np.array([r["lateral_mm"] for r in ok])
    late = [r for r in ok if r["seal_after_samples"] is None or r["seal_after_samples"] > 2]
    return {
        "cycle_time_s": m["cycle_time_s"],
        "trials": m["trials"],
        "successes": m["successes"],
        "failures": m["failures"],
        "pick_scale": pick_scale(cfg.pick_and_place, dt),
        "pick_ramp_s": tm.pick_ramp_s,
        "seal_dwell_s": tm.pick_dwell_s,
        "final_hold_s": tm.return_hold_s,
        "contacts_evaluated": len(ok),
        "contact_speed_mm_s_mean": float(np.mean([r["speed_mm_s"] for r in ok])),
        "contact_error_deg_mean": dict(zip(AXES, err.mean(axis=0).tolist(), strict=True)),
        "contact_error_deg_sd": dict(zip(AXES, err.std(axis=0).tolist(), strict=True)),
        "contact_lateral_mm_mean": float(lat.mean()),
        "contact_lateral_mm_max": float(lat.max()),
        "sealed_within_2_samples_of_contact": len(ok) - len(late),
        "late_or_no_seal": late,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=Path("runs/pick_contact"))
    ap.add_argument("--cycles", default="1.8,1.6")
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--resume", action="store_true", help="reuse completed runs")
    ap.add_argument("--json", type=Path, default=RESULT)
    a = ap.parse_args()
    points: list[dict[str, Any]] = []
    for c in (float(x) for x in a.cycles.split(",")):
        for plan in PLANS:
            run = a.out / f"cycle_{c:.2f}_{plan}"
            args = command(a.sweep, run, c, plan, a.trials)
            if not (a.resume and (run / "metrics.json").is_file()):
                extra = ["--force"] if run.exists() else []
                print("+ softarm", " ".join(args), flush=True)
                subprocess.run([*_softarm(), *args, *extra], check=True)
            row = {"plan": plan, **summary(run), "command": "softarm " + " ".join(args)}
            points.append(row)
            print(f"  {c:.2f} s {plan}: {row['successes']}/{row['trials']}, contact "
                  f"{row['contact_lateral_mm_mean']:.2f} mm mean", flush=True)  # fmt: skip
    out = {
        "benchmark": "the pick at the contact: ramps and dwell scaled uniformly vs kept (twin)",
        "command": f".venv/bin/python benchmarks/pick_contact.py --sweep {a.sweep} --out {a.out} "
        f"--cycles {a.cycles} --trials {a.trials}",
        "evaluation": "contact sample and radial speed from the twin's truth (evaluation only); "
        "errors from the stack's measured angles and set point",
        "points": points,
    }
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
