"""The ejection boost from the identified model: the boosted crossover, its stability table over
the (p̄, m) grid, and the joint learning's certificate against the boosted (time-varying) loop.

    PYTHONPATH=src python benchmarks/eject_boost.py --model RUN/identify/model.json \
        [--config FILE] [--set KEY=VALUE ...] [--label NAME] \
        [--out benchmarks/results/eject_boost.json]

``control.eject_boost`` is set to ``grid_margins`` (the rule, :mod:`softarm.tasks.eject_boost`);
the cycle's own crossover is the stack's (``control.crossover_*``). Reported: ω_c and ω_E
[rad/s]; at ω_E the least phase / gain / delay margins, 1/max|S| and the largest closed-loop
spectral radius over 5 p̄ × the loads of :func:`softarm.tasks.track_experiment.mass_grid_kg`,
both axes, with the loop delay rounded up to whole samples and without it; the mass-schedule
tolerance at mid p̄; and ρ / σ_max of the joint pick-and-place law (the problem ``softarm
pick-and-place`` builds, without the robust-weight rule) over its plant set, once on the
time-invariant loop and on the loop with the boost window on either path, ``loop`` (κ raised)
and ``deviation`` (:func:`softarm.tasks.eject_boost_cert.boost_certificate`). With ``--out``
an existing file, the result is added under ``--label`` (one file for several arms).
Everything from the identified model; nothing runs on the twin.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any


def main() -> None:
    from softarm.config import load_stack_config
    from softarm.control.margins import mass_tolerance_table
    from softarm.control.tuning import kappa_from_crossover
    from softarm.model.lpv import LPVModel
    from softarm.pipeline.pick_and_place import build_cycle
    from softarm.tasks import learning as lt
    from softarm.tasks import track_experiment as te
    from softarm.tasks.eject_boost import boost_crossovers, boost_window
    from softarm.tasks.eject_boost_cert import boost_certificate, certificate_figures
    from softarm.tasks.pick_and_place_run import joint_error_weight

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--label", default="default")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/eject_boost.json"))
    args = ap.parse_args()

    overrides = ["control.eject_boost=grid_margins", *args.overrides]
    cfg = load_stack_config(args.config, overrides, other_sections=("twin",))
    model = LPVModel.load(args.model)
    t0 = time.perf_counter()
    fb = te.feedback_config(cfg, model)
    cycle = build_cycle(cfg, model)
    base, w = boost_crossovers(cfg, model)
    window = boost_window(cfg, model, cycle.trajectory)
    ka, kb = kappa_from_crossover(model, w, te.nominal_pbar_bar(model))
    fb_e = replace(fb, kappa_alpha=ka, kappa_beta=kb)
    masses, delay = te.mass_grid_kg(cfg), te.delay_samples(cfg, model)
    out: dict[str, Any] = {
        "command": "PYTHONPATH=src python benchmarks/eject_boost.py --model RUN/identify/model.json"
        + "".join(f" --set {o}" for o in args.overrides)
        + f" --label {args.label}",
        "crossover_rad_s": base,
        "eject_crossover_rad_s": w,
        "phase_margin_deg": cfg.control.eject_phase_margin_deg,
        "gain_margin_db": cfg.control.eject_gain_margin_db,
        "delay_samples": delay,
        "window": None if window is None else {
            "start": window.start, "stop": window.stop, "ramp": window.ramp, "ratio": window.ratio
        },
    }  # fmt: skip
    for name, d in (("delay_rounded_up", delay), ("no_delay", 0)):
        s = te.stability_summary(model, fb_e, d, masses)["summary"]
        out[name] = {k: v for k, v in s.items() if k != "table"}
    out["mass_schedule_tolerance"] = mass_tolerance_table(model, fb_e, masses, delay)
    ls, ppc = cfg.learning, cfg.pick_and_place
    w_e = joint_error_weight(cycle, ls.w_e, ppc.seal_weight)
    n = cycle.trajectory.n_samples
    nominal = lt.nominal_systems(model, fb)
    weights = lt.make_weights(n, fb.dt_s, ls, w_e=w_e, w_du=ls.w_du * w_e / ls.w_e)
    qls = {a: lt.make_solver(nominal[a], weights, "dense").learning_matrices() for a in nominal}
    out["joint_certificate"] = {
        "without_boost": certificate_figures(boost_certificate(model, fb, None, n, qls, ls)),
        "with_boost_loop": certificate_figures(boost_certificate(model, fb, window, n, qls, ls)),
        "with_boost_deviation": certificate_figures(
            boost_certificate(model, fb, window, n, qls, ls, path="deviation")
        ),
    }
    out["seconds"] = time.perf_counter() - t0
    doc = json.loads(args.out.read_text()) if args.out.exists() else {}
    doc[args.label] = out
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    s = out["delay_rounded_up"]
    print(f"{args.label}: ω_c {base:.2f}, ω_E {w:.2f} rad/s; {s}")
    print(json.dumps(out["joint_certificate"], indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
