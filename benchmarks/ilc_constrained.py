"""Benchmark: constrained norm-optimal ILC (sparse QP) beside the closed form, N up to 10⁴ per axis.

Run from the repository root::

    .venv/bin/python benchmarks/ilc_constrained.py [--repeats 5] [--all]

Model: the realised closed loop (PID with roll-off, Tustin, 50 Hz, 6 states per axis) of a
constant-in-p̄ LPV model with the parameters identified on the default twin at p̄ = 1.10 bar
(η ≈ 8.0 N·m/bar, T ≈ 3.2 ms, d ≈ 0.135 N·m·s, k ≈ 9.4 N·m), κ from the default config. Weights:
the config's (W_e = 1, W_Δu = 0.05, W_u̇ = 3e-5). Problem: both axes at once, a 60° move in
0.3 s repeated along the horizon, trial-j actuation from the nominal model, limits p_max = 3 bar,
|Δp| ≤ 2.5 bar, venting 4 bar/s and filling 8 bar/s, so that the rate limits bind. Each timing
is the wall-clock median over repeats of the full constrained update (assembly + solve) next to
the closed-form update of both axes (structured solver; the dense one is O(N³) at N = 10⁴ and
benchmarked in ``ilc_solvers.py``). Results go to ``benchmarks/results/ilc_constrained.json``.

Solvers: the sparse QP with PIQP, Clarabel, OSQP, and the working-set dual method
(``workset``, :mod:`softarm.ilc.workset`; its factored closed form is kept between updates, so
its ``update_s`` excludes the factorisation, reported apart as ``first_update_s``). Each
timing is given as wall clock and as the CPU time of this process (``*_cpu_s``; one BLAS
thread, so on an idle machine the two agree — on the shared machine the wall clock also counts
the other processes). Clarabel and OSQP take 1–2 minutes per update at N = 10⁴; they run there
only with ``--all``, otherwise their figures of the previous JSON are carried over, marked so.
The working-set method alone also runs at N = 2·10⁴.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from softarm.ilc import StructuredNormOptimalILC  # noqa: E402
from softarm.ilc.constrained import (  # noqa: E402
    SOLVERS,
    ActuationLimits,
    ConstrainedNormOptimalILC,
    ConstrainedSolveError,
)
from softarm.ilc.lifted import toeplitz_matvec  # noqa: E402
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial  # noqa: E402
from softarm.simconfig import load_config  # noqa: E402
from softarm.tasks import learning as lt  # noqa: E402
from softarm.tasks import track_experiment as te  # noqa: E402

HORIZONS = (141, 1000, 10000, 20000)
SLOW = {"clarabel": 10000, "osqp": 10000}  # horizons from which a solver needs --all
ONLY_WORKSET_FROM = 20000
AXES = ("alpha", "beta")
PARAMS = {"eta": 7.98, "T": 0.00318, "d": 0.1346, "k": 9.39}


def model() -> LPVModel:
    ax = AxisModel(**{k: ParamPolynomial((v,)) for k, v in PARAMS.items()})
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)


def case(n: int) -> tuple[Any, ...]:
    cfg = load_config()
    m = model()
    fb = te.feedback_config(cfg, m)
    loops = {a: lt.loop_model(m, fb, a) for a in AXES}
    w = lt.make_weights(n, fb.dt_s, cfg.learning)
    t = np.arange(n) * fb.dt_s
    period = 1.2  # s: a 60° move in 0.3 s, hold, back, hold
    phase = np.mod(t, period) / 0.3
    ramp = np.clip(phase, 0, 1) - np.clip(phase - 2, 0, 1)
    r = np.radians(60.0) * (ramp - 0.5)
    ref = {"alpha": r, "beta": 0.1 * r}
    u = {a: np.zeros(n) for a in AXES}
    h = {a: lp.angle for a, lp in loops.items()}
    e = {a: ref[a] - toeplitz_matvec(_markov(h[a], n), ref[a]) for a in AXES}
    dp = {a: toeplitz_matvec(loops[a].actuation_markov(n), ref[a]) for a in AXES}
    # the per-axis Δp rows of the 1.5 bar cap the committed results were measured with (the
    # controller's default is now the bellows limit alone, control.dp_limit_bar None)
    lim = ActuationLimits(np.full(n, 1.0), 3.0, 1.5, 4.0, 0.05, fb.dt_s, 8.0)
    return loops, lim, u, e, dp, {a: w for a in AXES}, h


def _markov(sys: Any, n: int) -> np.ndarray:
    from softarm.ilc.lifted import markov_parameters

    return markov_parameters(sys, n)


def median_time(fn: Any, repeats: int) -> tuple[float, float, Any]:
    """Median wall-clock and CPU seconds of ``fn()`` over ``repeats`` calls, and its result."""
    times, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(times), statistics.median(cpu), out


def bench(n: int, repeats: int, run_all: bool, previous: dict[str, Any]) -> dict[str, Any]:
    loops, lim, u, e, dp, w, h = case(n)
    row: dict[str, Any] = {"n_per_axis": n}
    closed = {a: StructuredNormOptimalILC(h[a], w[a]) for a in AXES}
    t_cf, c_cf, unc = median_time(lambda: {a: closed[a].update(u[a], e[a]) for a in AXES}, repeats)
    row["closed_form_update_s"] = t_cf
    row["closed_form_update_cpu_s"] = c_cf
    ref = None
    for s in SOLVERS:
        if n >= ONLY_WORKSET_FROM and s != "workset":
            continue
        if n >= SLOW.get(s, n + 1) and not run_all:
            if s in previous:
                row[s] = {"carried_over_from_previous_run": previous[s]}
            continue
        c = ConstrainedNormOptimalILC(loops, lim, s)
        t1, c1 = time.perf_counter(), time.process_time()
        try:
            c.update(u, e, dp, w)  # first update: the workset method factors here
            first = (time.perf_counter() - t1, time.process_time() - c1)
            t_qp, c_qp, st = median_time(lambda c=c: c.update(u, e, dp, w), repeats)
        except ConstrainedSolveError as exc:
            row[s] = {"failed": str(exc)}
            print(f"N={n:6d} {s:9s}: failed ({exc})")
            continue
        x = np.concatenate([st.corrections[a] for a in AXES])
        ref = x if ref is None else ref
        keys = ("iterations", "variables", "working_set", "active_rows", "colors")
        keys += ("reach_samples", "solves", "rejected_steps", "natural_residual")
        row[s] = {
            "update_s": t_qp,
            "update_cpu_s": c_qp,
            "first_update_s": first[0],
            "first_update_cpu_s": first[1],
            "assembly_s": st.info["assembly_seconds"],
            **{k: st.info[k] for k in keys if k in st.info},
            "rows": st.info["rows"],
            "status": st.status,
            "max_predicted_violation_bar": max(st.predicted_violation.values()),
            "max_abs_diff_to_first_solver_rad": float(np.max(np.abs(x - ref))),
        }
        print(
            f"N={n:6d} {s:9s}: update {t_qp:8.3f} s wall, {c_qp:8.3f} s CPU "
            f"({st.info.get('iterations')} it.), closed form {t_cf * 1e3:.2f} ms"
        )
    unc_viol = lim.violation(
        ConstrainedNormOptimalILC(loops, lim).predict(dp, {a: unc[a] - u[a] for a in AXES})
    )
    row["closed_form_predicted_violation_bar"] = unc_viol
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="repeats per timing (median)")
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "results" / "ilc_constrained.json",
    )
    ap.add_argument("--all", action="store_true", help="Clarabel and OSQP at N = 1e4 too")
    args = ap.parse_args()
    previous: dict[int, Any] = {}
    if args.out.exists():
        old = json.loads(args.out.read_text())
        for r in old.get("results", []):
            previous[r["n_per_axis"]] = {
                k: v.get("carried_over_from_previous_run", v)
                for k, v in r.items()
                if isinstance(v, dict) and k in SOLVERS
            }
    import clarabel
    import osqp
    import piqp

    load_start = os.getloadavg()[0]
    rows = [bench(n, args.repeats, args.all, previous.get(n, {})) for n in HORIZONS]
    result = {
        "benchmark": "ilc_constrained",
        "model": f"realised closed loop of a constant LPV model {PARAMS}, default config",
        "limits": "p_max 3 bar, |dp| 2.5 bar, margin 0.05 bar, vent 4 bar/s, fill 8 bar/s",
        "statistic": f"median wall-clock and CPU seconds over {args.repeats} repeats",
        "target": "QP update at N = 1e4 per axis <= 1 s",
        "environment": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "clarabel": clarabel.__version__,
            "osqp": osqp.__version__,
            "piqp": getattr(piqp, "__version__", "?"),
            "cpus": os.cpu_count(),
            "load_average_1min_at_start": load_start,
            "load_average_1min_at_end": os.getloadavg()[0],
        },
        "note": "shared machine: other processes may run concurrently; see load_average",
        "results": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
