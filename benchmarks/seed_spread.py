"""The seed spread of a figure, and whether other runs' figures lie within it (shared by the
benchmarks that compare a run against the in-process run over many seeds).

With ``n`` exchangeable seeds, a new sample from the same distribution falls outside their
[min, max] with probability ``2 / (n + 1)`` (0.33 for 5 seeds, 0.095 for 20): a figure outside
the range of 5 seeds says little. :func:`band` therefore gives the range over as many seeds as
were run, with the 5th and 95th percentiles, and :func:`placement` where a value falls among
them. :func:`shift_p_value` asks whether a *group* of runs (e.g. every link seed) sits higher
than the seeds as a whole: the exact one-sided permutation p-value of the group's mean.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

MAX_SUBSETS = 200_000  # beyond this many group subsets, a seeded Monte-Carlo draw of them


def band(values: Sequence[float]) -> dict[str, Any]:
    """Spread of ``values`` over the seeds: ``n``, ``min``, ``p5``, ``median``, ``p95``,
    ``max`` (percentiles linearly interpolated, numpy's default) and ``outside_probability``
    = 2/(n+1), the chance that one more seed lands outside [min, max]."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0}
    p5, med, p95 = (float(np.percentile(v, q)) for q in (5, 50, 95))
    return {
        "n": int(v.size),
        "min": float(v.min()),
        "p5": p5,
        "median": med,
        "p95": p95,
        "max": float(v.max()),
        "outside_probability": round(2.0 / (v.size + 1), 4),
    }


def placement(value: float, values: Sequence[float]) -> dict[str, Any]:
    """Where ``value`` falls among the seeds' ``values``: ``inside`` [min, max], ``excess``
    beyond the range (0 when inside, in the figure's unit) and ``rank_fraction``, the share of
    seeds whose value is below it (ties count half; 0: below all, 1: above all)."""
    v = np.asarray(values, dtype=float)
    lo, hi = float(v.min()), float(v.max())
    rank = (np.sum(v < value) + 0.5 * np.sum(v == value)) / v.size
    return {
        "value": float(value),
        "inside": bool(lo <= value <= hi),
        "excess": round(max(lo - value, value - hi, 0.0), 4),
        "rank_fraction": round(float(rank), 4),
    }


def shift_p_value(group: Sequence[float], others: Sequence[float], seed: int = 0) -> float:
    """One-sided permutation p-value that ``group`` has a higher mean than ``others``.

    Under the null hypothesis (all values exchangeable), every way of picking ``len(group)`` of
    the pooled values as the group is equally likely; the p-value is the share of those picks
    whose mean is at least the observed group mean. Exact when there are at most
    :data:`MAX_SUBSETS` picks, else estimated from that many seeded random picks.
    """
    g = np.asarray(group, dtype=float)
    pooled = np.concatenate([g, np.asarray(others, dtype=float)])
    k, n = g.size, pooled.size
    if k == 0 or k == n:
        raise ValueError(f"group must have between 1 and {n - 1} values, got {k}")
    observed = g.mean() - 1e-12 * max(1.0, abs(g.mean()))  # ties count as "at least"
    if math.comb(n, k) <= MAX_SUBSETS:
        means = np.fromiter(
            (pooled[list(c)].mean() for c in itertools.combinations(range(n), k)), float
        )
    else:
        rng = np.random.default_rng(seed)
        picks = np.argsort(rng.random((MAX_SUBSETS, n)), axis=1)[:, :k]
        means = pooled[picks].mean(axis=1)
    return float(np.mean(means >= observed))
