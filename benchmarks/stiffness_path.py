"""Stiffness along the trajectory: what the model predicts and what the twin measures.

    PYTHONPATH=src python benchmarks/stiffness_path.py --model RUN/identify/model.json \
        --config RUN/config.yaml [--runs constant=RUN_A stiff=RUN_B ...] \
        [--out benchmarks/results/stiffness_path.json] [--figures docs/figures]

Model side (nothing runs on the twin): the figures of :func:`softarm.tasks.stiffness_opt.predict`
(iteration-0 lag over the carry, the ejection's torque-impulse sensitivity, the pressure cost and
the static bellows headroom) for constant p̄, for each single basis function at its largest
value, for the largest path and for the optimised path at several pressure weights λ; and the
certificate of the joint law over the LTV plants of the path
(:func:`softarm.tasks.stiffness_cert.certificates`) for constant p̄ and the largest path.

Twin side (``--runs``): from each ``softarm pick-and-place`` run directory the success count,
the worst and mean ejection error over the trials, the iteration-0 and learnt carry
(``learn_carry``) errors and the path it ran with (its ``config.yaml``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np


def _setup(model_path: Path, config: Path) -> tuple[Any, ...]:
    from softarm import pipeline
    from softarm.config import load_stack_config
    from softarm.model.lpv import LPVModel
    from softarm.tasks import track_experiment as te
    from softarm.tasks.pick_and_place_run import joint_error_weight

    cfg = load_stack_config(config, other_sections=("twin",))
    cfg = cfg.model_copy(
        update={"pick_and_place": cfg.pick_and_place.model_copy(
            update={"stiffness_path_bar": (0.0, 0.0, 0.0)})}
    )  # fmt: skip
    model = LPVModel.load(model_path)
    fb = te.feedback_config(cfg, model)
    cycle = pipeline.build_cycle(cfg, model)
    base = cycle.trajectory
    w_e = joint_error_weight(cycle, cfg.learning.w_e, cfg.pick_and_place.seal_weight)
    return cfg, model, fb, base, te.limits(cfg), te.delay_samples(cfg, model), w_e


def model_side(model_path: Path, config: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    from softarm.control import stiffness_path as sp
    from softarm.tasks import stiffness_cert as sc
    from softarm.tasks import stiffness_opt as so

    cfg, model, fb, base, lim, delay, w_e = _setup(model_path, config)
    rng = model.pbar_range_bar
    cmax = sp.max_coefficients(base, rng)
    out: dict[str, Any] = {"pbar_range_bar": list(rng), "loop_delay_samples": delay}
    out["max_coefficients_bar"] = dict(zip(sp.COEFFS, map(float, cmax), strict=True))
    paths: dict[str, np.ndarray] = {"constant": np.zeros(3)}
    for j, name in enumerate(sp.COEFFS):
        c = np.zeros(3)
        c[j] = cmax[j]
        paths[f"only_{name}"] = c
    paths["largest"] = cmax.copy()
    pred = {}
    for name, c in paths.items():
        t = sp.apply_path(base, sp.StiffnessPath.from_vector(c), rng)
        pred[name] = {"coefficients_bar": list(map(float, c)),
                      **so.predict(model, fb, t, base, lim, delay)}  # fmt: skip
    out["predicted"] = pred
    opt = {}
    for lam in (0.0, 1.0, 10.0):
        t0 = time.perf_counter()
        r = so.optimise(model, fb, base, lim, so.OptimisationSettings(lam=lam), delay)
        r["seconds"] = time.perf_counter() - t0
        opt[f"lambda={lam:g}"] = r
        paths[f"optimised lambda={lam:g}"] = np.array(list(r["coefficients_bar"].values()))
    out["optimised"] = opt
    ls = cfg.learning
    w_du = ls.w_du * w_e / ls.w_e
    cert = {}
    for name in ("constant", "largest"):
        t = sp.apply_path(base, sp.StiffnessPath.from_vector(paths[name]), rng)
        cert[name] = sc.certificates(model, fb, t, ls, w_e, w_du)
    out["ltv_certificate"] = cert
    return out, {"base": base, "paths": paths, "model": model, "fb": fb, "delay": delay}


def _jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _pressures(h5: Path) -> dict[str, Any]:
    """What stiffening costs, from the run's final joint cycle: the largest bellows set point
    [bar], the measured pressure summed over the three bellows and integrated over the cycle
    [bar·s] (a proxy for the air held) and the saturated controller samples."""
    import h5py

    with h5py.File(h5, "r") as f:
        sp_bar, p_bar = f["command/p_sp_bar"][()], f["measured/p_bar"][()]
        dt = float(np.median(np.diff(f["time_s"][()])))
        sat = int(f["info/saturated_alpha"][()].sum() + f["info/saturated_beta"][()].sum())
    return {
        "final_cycle_max_setpoint_bar": float(np.max(sp_bar)),
        "final_cycle_pressure_integral_bar_s": float(np.sum(p_bar) * dt),
        "final_cycle_saturated_samples": sat,
    }


def twin_side(runs: dict[str, Path]) -> dict[str, Any]:
    import yaml

    out: dict[str, Any] = {}
    for name, d in runs.items():
        m = json.loads((d / "metrics.json").read_text())
        trials = _jsonl(d / "trials" / "manifest.jsonl")
        ok = [t for t in trials if t["success"]]
        ej = {a: [t["eject_max_error_deg"][a] for t in ok] for a in ("alpha", "beta")}
        post = {a: [t["post_eject_max_error_deg"][a] for t in ok] for a in ("alpha", "beta")}
        lc = json.loads((d / "learn_carry" / "metrics.json").read_text())
        cfg = yaml.safe_load((d / "config.yaml").read_text())
        out[name] = {
            "stiffness_path_bar": cfg["pick_and_place"].get("stiffness_path_bar"),
            "seed": json.loads((d / "provenance.json").read_text()).get("seed"),
            "successes": m["successes"],
            "trials": m["trials"],
            "iteration0_successes": m["iteration0"]["successes"],
            "eject_max_error_deg": m["eject_max_error_deg"],
            "eject_mean_error_deg": {a: float(np.mean(v)) for a, v in ej.items()},
            "eject_sem_deg": {a: float(np.std(v, ddof=1) / np.sqrt(len(v))) for a, v in ej.items()},
            "post_eject_max_error_deg": {a: float(np.max(v)) for a, v in post.items()},
            "landing_offset_rms_mm": float(
                1e3 * np.sqrt(np.mean([np.sum(np.square(t["landing_offset_m"])) for t in ok]))
            ),
            "learn_carry_iteration0": {
                "rms_deg": {a: v[0] for a, v in lc["rms_error_deg"].items()},
                "max_deg": {a: v[0] for a, v in lc["max_error_deg"].items()},
            },
            "learn_carry_final": {
                "rms_deg": {a: v[-1] for a, v in lc["rms_error_deg"].items()},
                "max_deg": {a: v[-1] for a, v in lc["max_error_deg"].items()},
            },
            "joint_final_rms_deg": {a: v[-1] for a, v in m["learning"]["rms_error_deg"].items()},
            **_pressures(d / "joint" / "final_cycle.h5"),
            "per_trial_eject_deg": ej,
        }
    return out


def figures(ctx: dict[str, Any], twin: dict[str, Any], fig_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from softarm.control import stiffness_path as sp
    from softarm.ilc import ltv
    from softarm.tasks import stiffness_opt as so

    base, model, fb, delay = ctx["base"], ctx["model"], ctx["fb"], ctx["delay"]
    t = base.time_s
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for name in ("constant", "optimised lambda=1", "largest"):
        tr_ = sp.apply_path(base, sp.StiffnessPath.from_vector(ctx["paths"][name]),
                            model.pbar_range_bar)  # fmt: skip
        axs[0].plot(t, tr_.pbar_bar, label=name)
        n = t.size
        w = np.zeros(n)
        w[tr_.phase("eject").start] = so.IMPULSE_NMS / fb.dt_s
        for k, a in enumerate(("alpha", "beta")):
            loops = ltv.ltv_loops(model, fb, a, tr_.pbar_bar, tr_.mass_kg, delay)
            y = ltv.ltv_response(loops, np.zeros(n), None, w, ltv.torque_columns(model, loops))
            axs[1 + k].plot(t[1:], np.degrees(y[:-1]) * 1e3, label=name)
    for ax in axs:
        for ph in ("carry", "eject", "return"):
            sl = base.phase(ph)
            ax.axvspan(sl.start * base.dt_s, sl.stop * base.dt_s, color="0.9")
    axs[0].set_ylabel("planned p̄ [bar]")
    axs[1].set_ylabel("α per mN·m·s [mdeg]")
    axs[2].set_ylabel("β per mN·m·s [mdeg]")
    axs[2].set_xlabel("cycle time [s] (grey: carry, eject, return)")
    axs[0].legend(fontsize=8)
    axs[1].set_title("predicted response to a 1 mN·m·s angular impulse at the ejection", fontsize=9)
    eject = base.phase("eject")
    for ax in axs[1:]:
        ax.set_xlim(eject.start * base.dt_s - 0.3, eject.stop * base.dt_s + 0.5)
    axs[0].set_xlim(0, t[-1])
    fig.tight_layout()
    names = ["stiffness_path_model.png"]
    fig.savefig(fig_dir / names[0], dpi=110)
    plt.close(fig)
    if twin:
        fig, axs = plt.subplots(1, 2, figsize=(9, 4))
        labels = list(twin)
        for k, a in enumerate(("alpha", "beta")):
            data = [twin[n]["per_trial_eject_deg"][a] for n in labels]
            axs[k].boxplot(data)
            axs[k].set_xticks(range(1, len(labels) + 1), labels, rotation=20, fontsize=8)
            axs[k].set_title(f"twin: max |error| over (E), {a} [deg] per trial", fontsize=9)
        fig.tight_layout()
        names.append("stiffness_path_twin.png")
        fig.savefig(fig_dir / names[1], dpi=110)
        plt.close(fig)
    return names


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--config", type=Path, required=True)
    ap.add_argument("--runs", nargs="*", default=[], help="NAME=RUN_DIR of pick-and-place runs")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/stiffness_path.json"))
    ap.add_argument("--figures", type=Path, default=Path("docs/figures"))
    args = ap.parse_args()
    for r in args.runs:
        if "=" not in r:
            ap.error(f"--runs: expected NAME=RUN_DIR, got {r!r}")
    runs = {k: Path(v) for k, v in (r.split("=", 1) for r in args.runs)}
    model_out, ctx = model_side(args.model, args.config)
    twin = twin_side(runs)
    args.figures.mkdir(parents=True, exist_ok=True)
    figs = figures(ctx, twin, args.figures)
    doc = {"model": model_out, "twin": twin, "figures": figs,
           "command": "benchmarks/stiffness_path.py " + " ".join(
               f"NAME={n}" for n in runs)}  # fmt: skip
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out} and {', '.join(figs)}")


if __name__ == "__main__":
    main()
