"""Benchmark: the return move learnt with and without the constrained update (issue 16).

    .venv/bin/python benchmarks/ilc_return.py RUN_DIR [--set key=value ...] [--iterations 10]
        --model MODEL.json [--out benchmarks/results/ilc_return.json] [--label NAME]

Learns ``--task return`` (:func:`softarm.pipeline.learn_phase`, the same step as ``softarm
learn``) on the twin (seed ``--seed``, 0 by default), into ``RUN_DIR/learn_unconstrained`` and
``RUN_DIR/learn_constrained`` (``learning.constraints`` false / true, every other setting from the
config and ``--set``), and records per iteration what the stack measures and commands: max and
RMS error per axis (the step's metrics), the largest bellows setpoint and measured pressure
against ``safety.max_pressure_bar``, the controller's |Δp| against ``control.dp_limit_bar`` (from
the setpoints through ξ⁻¹), and the samples in which a valve saturated (``saturated_ticks`` of
the measurement: all inner ticks of the step = fully open) with the longest run of consecutive
ones. The backend is wrapped only to record these; nothing reaches the learning. Then the
floor of :mod:`softarm.ilc.constrained_floor` (free pressures: any control; ξ: the stack) with
the same limits and margin. Writes one JSON entry per ``--label``. This script only measures.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402


class _Recorder:
    """A backend that forwards everything and keeps each trial's setpoints and measurements."""

    def __init__(self, inner: Any, trials: list[dict[str, list[Any]]]) -> None:
        self.inner, self.trials = inner, trials

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def step(self, command: Any) -> Any:
        m = self.inner.step(command)
        if self.trials:
            t = self.trials[-1]
            t["sp"].append([float(v) for v in command.p_sp_bar])
            t["p"].append([float(v) for v in m.p_bar])
            t["sat"].append(int(m.saturated_ticks))
            t["angles"].append([float(m.alpha_rad), float(m.beta_rad)])
        return m


class _RecordingCell:
    """The twin cell with recording backends (a new trial record at every reset)."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.trials = inner, []
        self.kind = inner.kind

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> Any:
        return _Recorder(self.inner.backend(load_kg, with_object), self.trials)

    def reset(self, backend: Any, sp: Any, settle: float, trial: int) -> Any:
        self.trials.append({"index": trial, "sp": [], "p": [], "sat": [], "angles": []})
        return self.inner.reset(backend.inner, sp, settle, trial)

    def observer(self, backend: Any) -> Any:
        return self.inner.observer(backend.inner)

    def snapshot(self, backend: Any) -> Any:
        return self.inner.snapshot(backend.inner)

    def restore(self, backend: Any, state: Any) -> None:
        self.inner.restore(backend.inner, state)


def _longest(flags: np.ndarray) -> int:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def trial_limits(rec: dict[str, Any], cfg: Any, ticks: int) -> dict[str, Any]:
    """What trial ``rec`` commanded and measured against the limits."""
    from softarm.allocation import BellowsGeometry, xi_inverse

    sp, p, sat = np.asarray(rec["sp"]), np.asarray(rec["p"]), np.asarray(rec["sat"])
    _, dpa, dpb = xi_inverse(
        sp[:, 0], sp[:, 1], sp[:, 2], BellowsGeometry(cfg.arm.bellows_angles_deg)
    )
    dp = np.maximum(np.abs(dpa), np.abs(dpb))
    rate = np.diff(p, axis=0) * cfg.timing.outer_rate_hz  # measured bellows rate [bar/s]
    return {
        "max_measured_fill_rate_bar_s": float(rate.max()),
        "max_measured_vent_rate_bar_s": float(-rate.min()),
        "max_setpoint_bar": float(sp.max()),
        "max_measured_bar": float(p.max()),
        "setpoints_above_max_pressure": int(np.sum(sp.max(axis=1) > cfg.safety.max_pressure_bar)),
        "max_abs_dp_bar": float(dp.max()),
        # at the cap when one is set, else at the derived limit (the highest setpoint at p_max)
        "samples_at_dp_limit": int(np.sum(dp >= cfg.control.dp_limit_bar - 1e-9))
        if cfg.control.dp_limit_bar is not None
        else int(np.sum(sp.max(axis=1) >= cfg.safety.max_pressure_bar - 1e-9)),
        "samples_valve_saturated": int(np.sum(sat > 0)),
        "samples_valve_fully_open": int(np.sum(sat >= ticks)),
        "longest_saturated_run": _longest(sat > 0),
        "longest_fully_open_run": _longest(sat >= ticks),
    }


def repeat_split(recs: list[dict[str, Any]], traj: Any) -> dict[str, Any]:
    """Repetitive and non-repetitive parts of the repeats of one correction, per axis [deg]:
    the mean error over the repeats (what learning could still remove) and the per-sample
    spread (ddof 1; what it cannot), with the largest of each and where."""
    from softarm.tasks import learning as lt

    n, first = traj.n_samples, lt.preroll_samples(traj)
    out: dict[str, Any] = {"repeats": len(recs)}
    for i, a in enumerate(("alpha", "beta")):
        ref = lt.lifted_reference(traj, a)[0]
        # step k's measurement is y_{k+1} (y_0 is the reset's): the lifted y_1..y_N
        y = np.array([np.asarray(r["angles"], float)[:n, i] for r in recs])
        e = np.degrees(ref - y)[:, first:]
        mean, sd = np.nanmean(e, axis=0), np.nanstd(e, axis=0, ddof=1)  # lost frames: NaN
        out[a] = {
            "max_error_per_repeat": np.nanmax(np.abs(e), axis=1).round(3).tolist(),
            "max_abs_mean_error": float(np.nanmax(np.abs(mean))),
            "at_sample": int(first + np.nanargmax(np.abs(mean))),
            "max_spread": float(np.nanmax(sd)),
            "spread_at_sample": int(first + np.nanargmax(sd)),
            "rms_spread": float(np.sqrt(np.nanmean(sd**2))),
        }
    return out


def learn(
    run_dir: Path,
    name: str,
    overrides: list[str],
    model_path: Path,
    iters: int,
    valve_rates: Any = None,
    seed: int = 0,
) -> dict[str, Any]:
    """One learning of the return into ``run_dir/name`` (the identified ``model_path``;
    ``valve_rates``: the identified rate limits of the constrained update, else the stated)."""
    from softarm import pipeline
    from softarm.sim.cell import TwinCell
    from softarm.simconfig import load_config
    from softarm.tasks import learning as lt

    sim = load_config(None, overrides)
    cfg = sim.stack()
    cell = _RecordingCell(TwinCell(sim, seed=seed))
    work = run_dir / name
    work.mkdir(parents=True, exist_ok=True)
    model = pipeline.load_model(model_path)
    res = pipeline.learn_phase(cfg, cell, model, "return", work, iters, valve_rates=valve_rates)
    pipeline.save_result(res, work)
    ticks = round(cfg.timing.inner_rate_hz / cfg.timing.outer_rate_hz)
    m = res.metrics
    per = [trial_limits(r, cfg, ticks) for r in cell.trials]
    n_learn = len(m["rms_error_deg"]["alpha"])
    return {
        "overrides": overrides,
        "rms_error_deg": m["rms_error_deg"],
        "max_error_deg": m["max_error_deg"],
        "actions": m["actions"],
        "limits_per_trial": per[:n_learn],
        "floor_repeats_limits": per[n_learn:],
        "repeat_split_check": repeat_split(
            cell.trials[:n_learn], lt.task_trajectory("return", model, cfg)[0]
        ),  # the learning trials: must equal max_error_deg
        "repeat_split": repeat_split(
            cell.trials[n_learn:], lt.task_trajectory("return", model, cfg)[0]
        ),
        "max_pressure_bar": cfg.safety.max_pressure_bar,
        "dp_limit_bar": cfg.control.dp_limit_bar,
        "pressure_limit_violated": any(t["setpoints_above_max_pressure"] for t in per),
        "converged_mean_over_repeats_deg": m["converged_mean_over_repeats_deg"],
        "valve_rates": m["certificate"].get("valve_rates"),
    }


def floors(overrides: list[str], model_path: Path, valve: Any = None) -> dict[str, Any]:
    """The LP floors of the return (free pressures and ξ) with the learning's limits (the
    identified ``valve`` rates when given, else the stated ones)."""
    from softarm import pipeline
    from softarm.allocation import BellowsGeometry
    from softarm.arm_spec import gravity_direction
    from softarm.control.min_time import ValveLimits
    from softarm.ilc.constrained_floor import tracking_floor
    from softarm.simconfig import load_config
    from softarm.tasks import learning as lt

    cfg = load_config(None, overrides).stack()
    model = pipeline.load_model(model_path)
    traj, _ = lt.task_trajectory("return", model, cfg)
    ref = {
        a: np.append(getattr(traj, f"{a}_rad"), getattr(traj, f"{a}_rad")[-1])
        for a in ("alpha", "beta")
    }
    ls, out = cfg.learning, {}
    pb = np.append(traj.pbar_bar, traj.pbar_bar[-1])
    path = pb if np.ptp(pb) > 0 else None  # a planned p̄(t) (stiffness path) bounds the bellows
    kw = {
        "weights_rad": [math.radians(1.5), math.radians(1.0)],  # the acceptance's targets
        "sample_dt_s": traj.dt_s,
        "weighted_from": lt.preroll_samples(traj) + 1,
        "geometry": BellowsGeometry(cfg.arm.bellows_angles_deg),
        "gravity_dir": gravity_direction(cfg.arm.orientation),
    }
    # free: pressures on a 10 ms grid; ξ: on the 20 ms grid of the setpoints (its schedule search
    # runs one LP per combination of switch samples)
    for margin, alloc, sub in (
        (0.0, "free", 2),
        (0.0, "delta", 1),
        (ls.constraint_margin_bar, "delta", 1),
    ):
        lim = ValveLimits(
            ls.valve_fill_rate_bar_s, ls.valve_rate_bar_s,
            cfg.safety.max_pressure_bar - margin,
            None if cfg.control.dp_limit_bar is None else cfg.control.dp_limit_bar - margin,
        )  # fmt: skip
        f = tracking_floor(model, ref, float(traj.pbar_bar[0]), lim, substeps=sub,
                           allocation=alloc, valve=valve, pbar_path_bar=path,
                           **kw)  # type: ignore[arg-type]  # fmt: skip
        key = f"{alloc} margin={margin:g} substeps={sub}"
        out[key] = {
            "s": f.s,
            "max_error_deg": {a: math.degrees(v) for a, v in f.max_error_rad.items()},
            "schedule": [list(x) for x in f.schedule],
            "rates_bar_s": [ls.valve_fill_rate_bar_s, ls.valve_rate_bar_s]
            if valve is None
            else "identified (valve_rates)",
        }
        print("floor", key, out[key], flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--model", type=Path, help="identified model (JSON; learn and floor)")
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--label", default="default")
    ap.add_argument("--only", choices=("learn", "floor", "both", "cycle"), default="both")
    ap.add_argument(
        "--cycle-run",
        type=Path,
        action="append",
        default=[],
        help="pick-and-place run whose joint cycles' return phase to measure",
    )
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/ilc_return.json"))
    ap.add_argument(
        "--valve-rates",
        choices=("stated", "identified"),
        default="stated",
        help="rate limits of the constrained update: the stated learning.valve_*_bar_s, or "
        "measured first by the valve-step stage into RUN_DIR/valves",
    )
    ap.add_argument("--skip-unconstrained", action="store_true")
    ap.add_argument("--seed", type=int, default=0, help="seed of the twin (noise, disturbances)")
    args = ap.parse_args()
    entry: dict[str, Any] = {"iterations": args.iterations, "overrides": args.overrides}
    entry["valve_rates_source"] = args.valve_rates
    entry["seed"] = args.seed
    rates = identified_rates(args.run_dir, args.overrides, args.model, args.seed) if (
        args.valve_rates == "identified") else None  # fmt: skip
    if rates is not None:
        entry["valve_rates"] = rates.record()
    if args.only in ("learn", "both"):
        runs = [("learn_unconstrained", "false"), ("learn_constrained", "true")]
        for name, flag in runs[1:] if args.skip_unconstrained else runs:
            ov = [*args.overrides, f"learning.constraints={flag}"]
            entry[name] = learn(args.run_dir, name, ov, args.model, args.iterations, rates,
                                args.seed)  # fmt: skip
            e = entry[name]
            mx = e["max_error_deg"]
            print(name, "max α", [round(v, 2) for v in mx["alpha"]], flush=True)
            print(name, "max β", [round(v, 2) for v in mx["beta"]], flush=True)
            print(name, "repeats", e["repeat_split"], flush=True)
    if args.only in ("floor", "both"):
        entry["floor"] = floors(args.overrides, args.model, rates)
    for run in args.cycle_run:
        entry.setdefault("cycle_return", {})[run.name] = cycle_return(run)
        print(run, entry["cycle_return"][run.name], flush=True)
    old = json.loads(args.out.read_text()) if args.out.is_file() else {}
    old[args.label] = entry
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(old, indent=1) + "\n")
    print(f"wrote {args.out} [{args.label}]")


def identified_rates(run_dir: Path, overrides: list[str], model_path: Path, seed: int = 0) -> Any:
    """The valve-step stage (:mod:`softarm.pipeline.valves`) on the twin into ``run_dir/valves``."""
    from softarm import pipeline
    from softarm.pipeline.valves import identify_valves
    from softarm.sim.cell import TwinCell
    from softarm.simconfig import load_config

    sim = load_config(None, overrides)
    res = identify_valves(sim.stack(), TwinCell(sim, seed=seed), pipeline.load_model(model_path))
    pipeline.save_result(res, run_dir / "valves")
    print("valve rates", res.metrics["min_rate_bar_s"], flush=True)
    return res.value


def cycle_return(run: Path) -> dict[str, Any]:
    """Return-phase errors and limits of a pick-and-place run's joint cycles (warm start, final)."""
    import h5py

    from softarm import pipeline
    from softarm.simconfig import load_config

    cfg = load_config(run / "config.yaml").stack()
    cycle = pipeline.build_cycle(cfg, pipeline.load_model(run / "identify" / "model.json"))
    tj = cycle.trajectory  # the move and its hold (phases return, return_hold)
    ph = slice(tj.phase("return").start, tj.phase("III").stop)
    ticks = round(cfg.timing.inner_rate_hz / cfg.timing.outer_rate_hz)
    out: dict[str, Any] = {}
    for stem in ("warm_start_cycle", "final_cycle"):
        with h5py.File(run / "joint" / f"{stem}.h5", "r") as f:
            cut = int(f.attrs.get("preroll_samples_cut", 0))
            sl = slice(ph.start - cut, ph.stop - cut)
            err = {
                a: np.degrees(f[f"info/sp_{a}_rad"][sl] - f[f"measured/{a}_rad"][sl])
                for a in ("alpha", "beta")
            }
            rec = {"sp": f["command/p_sp_bar"][sl].tolist(), "p": f["measured/p_bar"][sl].tolist(),
                   "sat": f["measured/saturated_ticks"][sl].tolist()}  # fmt: skip
        out[stem] = {
            "max_error_deg": {a: float(np.max(np.abs(e))) for a, e in err.items()},
            "rms_error_deg": {a: float(np.sqrt(np.mean(e**2))) for a, e in err.items()},
            "limits": trial_limits(rec, cfg, ticks),
        }
    return out


if __name__ == "__main__":
    main()
