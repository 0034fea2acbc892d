"""The mass schedule's stability certificate (docs/mass_estimation.md, "Schedule and its
stability") on an identified model, and, from a learnt run, whether the schedules the pipeline
really produces stay in the certified set.

    PYTHONPATH=src python benchmarks/schedule_rate.py --model RUN/identify/model.json \
        [--run RUN] [--trials 100] [--under-share 0.9] [--upper-kg 0.5] [--loads-kg 0.05 0.37] \
        [--post-samples 3] \
        [--config FILE] [--set KEY=VALUE ...] [--out benchmarks/results/schedule_rate.json]

Uses :mod:`softarm.control.schedule_rate` with the controller the stack builds for the model
(:func:`softarm.tasks.track_experiment.feedback_config`), the prior
``pick_and_place.object_mass_prior_kg`` (default 0.05-0.35 kg), the estimator's hold-off and the
limiter's down rate. Writes the certificate for plant loads over ``--loads-kg`` (default: the
prior, 20 g higher at the top) and S(m) = [a(m), upper], a(m) = max(m/2, m - share (m - frozen
floor)): the verified decay g, and the seal excursion's gain G for N = hold-off +
``--post-samples`` samples in [centre - post-samples x down step, upper]; and the frozen
spectral radius over the prior. With ``--run`` (a ``softarm pick-and-place`` run with
``pick_and_place.object_mass_prior_kg`` set, e.g. ``OUT/range`` of benchmarks/unknown_mass.py):
``--trials`` trials replayed from its learnt state (same trial indices, nothing written into the
run), and per trial the scheduled load the policy logged from the seal to the start of the
release against the twin's true mass (read here only to measure the coverage): samples outside
S(m), and whether the excursion's hypothesis (outside only in the first N samples, inside
[v_lo, upper]) holds.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np


def coverage(
    run: Path, n: int, floor: Any, upper: float, excursion: tuple[float, int]
) -> dict[str, Any]:
    """Replay ``n`` trials of ``run``; measure the schedule against S(m) = [floor(m), upper] and
    the seal excursion (its first N samples in [v_lo, upper])."""
    from softarm.pipeline.cycle_trial import cycle_trial
    from softarm.pipeline.identify import load_model
    from softarm.pipeline.mass_calibration import load_calibration
    from softarm.pipeline.pick_and_place import build_cycle
    from softarm.sim.cell import TwinCell
    from softarm.simconfig import load_config
    from softarm.tasks import pick_and_place_run as pr

    sim = load_config(run / "config.yaml")
    cfg = sim.stack()
    model = load_model(run / "identify" / "model.json")
    cycle = build_cycle(cfg, model)
    cell = TwinCell(sim, seed=0)
    trial = cycle_trial(cfg, cell, model, cycle, mass_calibration=load_calibration(run))
    corr = pr.learnt_correction(run / "joint")
    release = cycle.trajectory.phase("E").start
    rows = []
    for i in range(n):
        _, rec = trial.run(corr, pr.TRIAL_INDEX + i)
        info = trial.last_log.info
        m = float(rec["truth"]["object_mass_kg"])
        seal = rec["mass"].get("seal_sample")
        if seal is None:
            rows.append({"trial": i, "true_kg": m, "sealed": False})
            continue
        sched = np.asarray(info["mass_sched_kg"], float)[seal:release]
        low, n_exc = excursion
        out_at = np.nonzero((sched < floor(m)) | (sched > upper))[0]
        late = out_at[out_at >= n_exc]
        head = sched[:n_exc]
        rows.append(
            {
                "trial": i,
                "true_kg": round(m, 5),
                "floor_kg": round(float(floor(m)), 5),
                "min_kg": round(float(np.min(sched)), 5),
                "min_ratio": round(float(np.min(sched) / m), 4),
                "max_kg": round(float(np.max(sched)), 5),
                "samples": int(sched.size),
                "outside": int(out_at.size),
                "last_outside_sample": int(out_at[-1]) if out_at.size else None,
                "excursion_holds": bool(late.size == 0 and np.all((head >= low) & (head <= upper))),
                "success": rec.get("success"),
            }
        )
    sealed = [r for r in rows if "outside" in r]
    return {
        "run": "OUT/range (benchmarks/unknown_mass.py)",
        "trials": n,
        "sealed": len(sealed),
        "inside_every_sample": sum(1 for r in sealed if r["outside"] == 0),
        "excursion_holds": sum(1 for r in sealed if r["excursion_holds"]),
        "true_load_range_kg": [
            min((r["true_kg"] for r in sealed), default=None),
            max((r["true_kg"] for r in sealed), default=None),
        ],
        "samples_outside": sum(r["outside"] for r in sealed),
        "min_margin_to_floor_kg": min((r["min_kg"] - r["floor_kg"] for r in sealed), default=None),
        "min_ratio": min((r["min_ratio"] for r in sealed), default=None),
        "max_scheduled_kg": max((r["max_kg"] for r in sealed), default=None),
        "per_trial": rows,
    }


def main() -> None:
    from softarm.config import load_stack_config
    from softarm.control.closed_loop import nominal_pbar_bar, pbar_grid_bar, realised_closed_loop
    from softarm.control.schedule_rate import certify_schedule, scheduled_floor
    from softarm.model.lpv import LPVModel
    from softarm.tasks.track_experiment import feedback_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--run", type=Path, default=None)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--under-share", type=float, default=0.9)
    ap.add_argument("--upper-kg", type=float, default=None)
    ap.add_argument("--loads-kg", type=float, nargs=2, default=None)
    ap.add_argument("--post-samples", type=int, default=3)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/schedule_rate.json"))
    args = ap.parse_args()

    cfg = load_stack_config(args.config, args.overrides, other_sections=("twin",))
    model = LPVModel.load(args.model)
    fb = feedback_config(cfg, model)
    pp = cfg.pick_and_place
    me = pp.mass_estimation
    lo, hi = prior = pp.object_mass_prior_kg or (0.05, 0.35)
    upper = args.upper_kg if args.upper_kg is not None else hi + 0.5 * (hi - lo)
    loads = tuple(args.loads_kg) if args.loads_kg is not None else (lo, hi + 0.02)
    holdoff = round(me.holdoff_s / fb.dt_s)
    n_exc = holdoff + args.post_samples
    v_lo = 0.5 * (lo + hi) - args.post_samples * me.rate_down_kg_s * fb.dt_s
    share = args.under_share
    t0 = time.perf_counter()
    c = certify_schedule(model, fb, loads, share, upper, (v_lo, n_exc))
    pbar = nominal_pbar_bar(model)
    grid = np.linspace(lo, hi, 3)
    frozen = {
        ax: {
            f"load {m:.3f} kg": {
                f"scheduled {v:.3f} kg": float(
                    np.max(
                        np.abs(
                            np.linalg.eigvals(
                                realised_closed_loop(
                                    model, fb, ax, pbar, float(m), controller_mass_kg=float(v)
                                ).A
                            )
                        )
                    )
                )
                for v in grid
            }
            for m in grid
        }
        for ax in ("alpha", "beta")
    }
    out: dict[str, Any] = {
        "command": "python benchmarks/schedule_rate.py --model RUN/identify/model.json "
        "--run RUN  (RUN = OUT/range of benchmarks/unknown_mass.py)",
        "prior_kg": list(prior),
        "controller_period_s": fb.dt_s,
        "configured_rates_kg_s": {"up": me.rate_limit_kg_s, "down": me.rate_down_kg_s},
        "certified_set": {
            "under_share": share,
            "min_ratio": 0.5,
            "upper_kg": upper,
            "floor_kg_at_verified_loads": dict(
                zip([f"{m:.3f}" for m in c.loops[0].masses_kg[::10]], c.lower_kg[::10], strict=True)
            ),
        },
        "certified": c.certified,
        "certified_for_any_rate": True,
        "verified_decay_per_period": c.decay,
        "verified_plant_loads": len(c.loops[0].masses_kg),
        "pbar_levels_bar": sorted({lc.pbar_bar for lc in c.loops}),
        "certified_plant_loads_kg": list(loads),
        "seal_excursion": {
            "start_kg": 0.5 * (lo + hi),
            "holdoff_samples": holdoff,
            "samples_N": n_exc,
            "low_kg": v_lo,
            "outside_S_from_load_kg": c.excursion_outside_from_kg,
            "gain_G": c.excursion_gain,
        },
        "frozen_spectral_radius_mid_pbar": {"pbar_bar": pbar, **frozen},
        "analysis_s": time.perf_counter() - t0,
    }
    if args.run is not None:
        levels = pbar_grid_bar(model, 3)

        def floor(m: float) -> float:
            return scheduled_floor(model, fb, m, share, levels)

        out["coverage"] = coverage(args.run, args.trials, floor, upper, (v_lo, n_exc))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    brief = {k: v for k, v in out.items() if "frozen" not in k and k != "coverage"}
    if "coverage" in out:
        brief["coverage"] = {k: v for k, v in out["coverage"].items() if k != "per_trial"}
    print(json.dumps(brief, indent=1))


if __name__ == "__main__":
    main()
