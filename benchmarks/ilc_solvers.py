"""Benchmark: dense vs structured norm-optimal ILC, setup and update time against the horizon N.

Run from the repository root::

    .venv/bin/python benchmarks/ilc_solvers.py [--repeats 7] [--dense-max 10000]

Model: the paper's nominal closed loop κη/(T s² + s + κη), κη = 20 1/s, T = 0.02 s, exact ZOH at
50 Hz. Weights: W_e = 1, W_Δu = 1e-2, W_u̇ = 1e-5 (scalar, so both solvers apply). Timings are
wall-clock medians over repeats; updates are timed after one untimed warm-up call, and the dense
setup at N = 10⁴ is measured once (the counts are stored). Results go to
``benchmarks/results/ilc_solvers.json``. No assertion is made; this script only measures.
"""

from __future__ import annotations

import os

# Single-threaded BLAS by default (set the variables to override): on a shared 2-core machine a
# multi-threaded OpenBLAS spin-waits when another process holds a core, which made dense
# matrix-vector products 30-50x slower and the figures meaningless. The structured solver is
# single-threaded anyway.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402

from softarm.ilc import (  # noqa: E402
    ILCWeights,
    NormOptimalILC,
    StructuredNormOptimalILC,
    closed_loop_example,
    lifted_matrix,
)

HORIZONS = (139, 1000, 10000)
DT = 0.02


def timed(
    fn: Callable[[], Any], repeats: int, warmup: bool = False
) -> tuple[float, list[float], Any]:
    """Median wall time [s] of ``repeats`` calls (after one untimed call if ``warmup``)."""
    times = []
    out = fn() if warmup else None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, out


def bench(n: int, repeats: int, dense_max: int) -> dict[str, Any]:
    sys = closed_loop_example(20.0, 0.02, DT)
    w = ILCWeights.create(n, DT, w_e=1.0, w_du=1e-2, w_udot=1e-5)
    rng = np.random.default_rng(n)
    u, e = rng.normal(size=n), rng.normal(size=n)
    row: dict[str, Any] = {"n": n}

    t_set, all_set, fast = timed(lambda: StructuredNormOptimalILC(sys, w), repeats)
    t_upd, _, u_fast = timed(lambda: fast.update(u, e), repeats * 3, warmup=True)
    row["structured"] = {
        "setup_s": t_set,
        "update_s": t_upd,
        "setup_repeats": len(all_set),
        "update_repeats": repeats * 3,
    }
    print(f"N={n:6d} structured: setup {t_set * 1e3:9.2f} ms, update {t_upd * 1e3:8.3f} ms")

    if n > dense_max:
        reason = f"skipped: N={n} > --dense-max={dense_max}"
        row["dense"] = {"skipped": reason}
        print(f"N={n:6d} dense: {reason}")
        return row
    dense_reps = repeats if n <= 1000 else 1  # N = 10⁴: O(N³) setup of tens of seconds, once
    t_lift, _, P = timed(lambda: lifted_matrix(sys, n), dense_reps)
    t_set, all_set, dense = timed(lambda: NormOptimalILC(P, w), dense_reps)
    t_upd, _, u_dense = timed(lambda: dense.update(u, e), max(repeats, 3), warmup=True)
    rel = float(np.linalg.norm(u_fast - u_dense) / np.linalg.norm(u_dense))
    row["dense"] = {
        "lift_s": t_lift,
        "setup_s": t_set,
        "update_s": t_upd,
        "setup_repeats": len(all_set),
        "update_repeats": max(repeats, 3),
        "memory_per_matrix_mb": n * n * 8 / 1e6,
    }
    row["structured_vs_dense_rel_diff"] = rel
    print(
        f"N={n:6d} dense:      setup {t_set * 1e3:9.2f} ms, update {t_upd * 1e3:8.3f} ms "
        f"(lift {t_lift * 1e3:.1f} ms); structured vs dense rel. diff {rel:.2e}"
    )
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="repeats per timing (median)")
    ap.add_argument("--dense-max", type=int, default=10000, help="largest N for the dense solver")
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "results" / "ilc_solvers.json",
        help="output JSON",
    )
    args = ap.parse_args()
    rows = [bench(n, args.repeats, args.dense_max) for n in HORIZONS]
    result = {
        "benchmark": "ilc_solvers",
        "model": "kappa_eta/(T s^2 + s + kappa_eta), kappa_eta=20 1/s, T=0.02 s, ZOH 50 Hz",
        "weights": {"w_e": 1.0, "w_du": 1e-2, "w_udot": 1e-5},
        "statistic": "median wall-clock seconds",
        "environment": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
            "blas_threads": os.environ["OPENBLAS_NUM_THREADS"],
            "load_average_1min_at_end": os.getloadavg()[0],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        },
        "note": "shared machine: other processes may run concurrently; see load_average",
        "results": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
