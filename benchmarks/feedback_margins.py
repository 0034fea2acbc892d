"""What limits the feedback's crossover: margins of the sampled loop over the (p̄, m) grid, the
mass-schedule tolerance, the joint learning's certificate, and the release error floor.

    PYTHONPATH=src python benchmarks/feedback_margins.py --model RUN/identify/model.json \
        [--crossovers 10 12 13 14 18] [--config FILE] [--set KEY=VALUE ...] \
        [--out benchmarks/results/feedback_margins.json]

With ``--set learning.certificate_latency=fractional`` the joint certificate covers the
measurement latency × {0, 1, 2} discretised exactly instead of one more whole sample
(→ ``benchmarks/results/feedback_margins_fractional.json``).

For each ω_c [rad/s] (κ_i = ω_c/η_i(p̄_nom)): the least phase/gain/delay margins and the largest
spectral radius of the realised loop over the grid of the stability table (5 p̄ × the loads of
:func:`softarm.tasks.track_experiment.mass_grid_kg`, at the loop delay rounded up to whole
samples and without it); the under/over mass-schedule tolerance at mid p̄; and the spectral
radius of the joint pick-and-place learning over its certified plant set (the same problem
``softarm pick-and-place`` builds, without the robust-weight rule). Also the crossover the
``grid_margins`` rule picks, and :func:`softarm.control.release_bound.release_error_floor` at
the place pose. Everything from the identified model; nothing runs on the twin.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any


def _row(cfg: Any, model: Any, cycle: Any, w: float, fb0: Any) -> dict[str, Any]:
    from softarm.control.margins import mass_tolerance_table
    from softarm.control.tuning import kappa_from_crossover
    from softarm.tasks import learning as lt
    from softarm.tasks import track_experiment as te
    from softarm.tasks.pick_and_place_run import joint_error_weight

    ka, kb = kappa_from_crossover(model, w, te.nominal_pbar_bar(model))
    fb = replace(fb0, kappa_alpha=ka, kappa_beta=kb)
    masses, delay = te.mass_grid_kg(cfg), te.delay_samples(cfg, model)
    out: dict[str, Any] = {"crossover_rad_s": w}
    for name, d in (("delay_rounded_up", delay), ("no_delay", 0)):
        s = te.stability_summary(model, fb, d, masses)["summary"]
        out[name] = {k: v for k, v in s.items() if k != "table"}
    out["mass_schedule_tolerance"] = mass_tolerance_table(model, fb, masses, delay)
    ls, ppc = cfg.learning, cfg.pick_and_place
    w_e = joint_error_weight(cycle, ls.w_e, ppc.seal_weight)
    problem = lt.ilc_problem(
        model,
        fb,
        cycle.trajectory,
        ls,
        w_e=w_e,
        w_du=ls.w_du * w_e / ls.w_e,
        p_max_bar=cfg.safety.max_pressure_bar,
        robust=False,
    )
    c = problem.summary
    out["joint_certificate"] = {
        k: c[k] for k in ("spectral_radius", "sigma_max", "worst_plant", "converges")
    }
    return out


def main() -> None:
    from softarm.config import load_stack_config
    from softarm.control.release_bound import release_error_floor
    from softarm.model.lpv import LPVModel
    from softarm.pipeline.pick_and_place import build_cycle
    from softarm.tasks import track_experiment as te

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--crossovers", type=float, nargs="+", default=[10, 12, 13, 14, 18])
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/feedback_margins.json"))
    args = ap.parse_args()

    cfg = load_stack_config(args.config, args.overrides, other_sections=("twin",))
    model = LPVModel.load(args.model)
    fb0 = te.feedback_config(cfg, model)
    cycle = build_cycle(cfg, model)
    t0 = time.perf_counter()
    grid_cfg = cfg.model_copy(
        update={"control": cfg.control.model_copy(update={"crossover_rule": "grid_margins"})}
    )
    rows = [_row(cfg, model, cycle, float(w), fb0) for w in args.crossovers]
    pp = cfg.pick_and_place
    pbar = float(cycle.trajectory.pbar_bar[cycle.trajectory.phase("E").start])
    result = {
        "command": "PYTHONPATH=src python benchmarks/feedback_margins.py --model "
        "RUN/identify/model.json"
        + "".join(f" --set {o}" for o in args.overrides)
        + " --crossovers "
        + " ".join(f"{w:g}" for w in args.crossovers),
        "certificate_latency": cfg.learning.certificate_latency,
        "default_rule_crossover_rad_s": te.crossover_rad_s(cfg, model),
        "grid_margins_rule": {
            "phase_margin_deg": cfg.control.grid_phase_margin_deg,
            "gain_margin_db": cfg.control.grid_gain_margin_db,
            "delay_samples": te.delay_samples(cfg, model),
            "crossover_rad_s": te.crossover_rad_s(grid_cfg, model),
        },
        "rows": rows,
        "release_error_floor_deg": release_error_floor(
            model,
            math.radians(pp.place_alpha_deg),
            math.radians(pp.place_beta_deg),
            pbar,
            float(cycle.mass_kg),
            fb0.dt_s,
            fb0.gravity_dir,
        ),
        "seconds": time.perf_counter() - t0,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=float) + "\n")
    for r in rows:
        c = r["joint_certificate"]["spectral_radius"]
        s = r["delay_rounded_up"]
        print(
            f"ω_c {r['crossover_rad_s']:5.1f}: PM {s['min_phase_margin_deg']:5.1f}°, "
            f"GM {s['min_gain_margin_db']:5.1f} dB, DM {1e3 * s['min_delay_margin_s']:5.1f} ms, "
            f"ρ_cl {s['max_pole_abs']:.4f}, joint ρ α {c['alpha']:.3f} β {c['beta']:.3f}"
        )
    print(f"grid rule: {result['grid_margins_rule']}")
    print(f"release floor: {result['release_error_floor_deg']}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
