"""The scheduled-load rate: what the slowly-varying analysis certifies against the configured
rate limit, on an identified model.

    PYTHONPATH=src python benchmarks/schedule_rate.py --model RUN/identify/model.json \
        [--config FILE] [--set KEY=VALUE ...] [--out benchmarks/results/schedule_rate.json]

Uses :mod:`softarm.control.schedule_rate` with the controller the stack would build for the
model (:func:`softarm.tasks.track_experiment.feedback_config`) and the prior range
``pick_and_place.object_mass_prior_kg`` (default 0.05–0.35 kg when the config has none).
Writes the certified rate, the step gain f(δ) at the configured limit, and the spectral radius
of the frozen loops (mid p̄) over the prior's grid of loads and scheduled loads.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def main() -> None:
    from softarm.config import load_stack_config
    from softarm.control.closed_loop import nominal_pbar_bar, realised_closed_loop
    from softarm.control.schedule_rate import rate_bound, step_gain
    from softarm.model.lpv import LPVModel
    from softarm.tasks.track_experiment import feedback_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/schedule_rate.json"))
    args = ap.parse_args()

    cfg = load_stack_config(args.config, args.overrides, other_sections=("twin",))
    model = LPVModel.load(args.model)
    fb = feedback_config(cfg, model)
    pp = cfg.pick_and_place
    prior = pp.object_mass_prior_kg or (0.05, 0.35)
    limit = pp.mass_estimation.rate_limit_kg_s
    t0 = time.perf_counter()
    certified = rate_bound(model, fb, prior)
    delta = limit * fb.dt_s
    f_cfg = step_gain(model, fb, prior, delta)
    pbar = nominal_pbar_bar(model)
    grid = np.linspace(prior[0], prior[1], 3)
    frozen = {
        axis: {
            f"load {m:.3f} kg": {
                f"scheduled {mc:.3f} kg": float(
                    np.max(
                        np.abs(
                            np.linalg.eigvals(
                                realised_closed_loop(
                                    model, fb, axis, pbar, float(m), controller_mass_kg=float(mc)
                                ).A
                            )
                        )
                    )
                )
                for mc in grid
            }
            for m in grid
        }
        for axis in ("alpha", "beta")
    }
    out = {
        "command": "python benchmarks/schedule_rate.py --model RUN/identify/model.json",
        "prior_kg": list(prior),
        "controller_period_s": fb.dt_s,
        "certified_rate_kg_s": certified,
        "configured_rate_kg_s": limit,
        "configured_over_certified": limit / certified,
        "step_gain_at_configured_rate": f_cfg,
        "descent_steps_over_prior_at_configured_rate": int(np.ceil((prior[1] - prior[0]) / delta)),
        "frozen_spectral_radius_mid_pbar": {"pbar_bar": pbar, **frozen},
        "analysis_s": time.perf_counter() - t0,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if "frozen" not in k}, indent=1))


if __name__ == "__main__":
    main()
