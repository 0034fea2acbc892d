r"""Valve rate limits from recorded pressure data (:class:`softarm.model.valve_rates.ValveRates`).

Input: the measured bellows pressures :math:`p_{X,k}` [bar gauge] and the valve board's mean
valve command :math:`v_{X,k} \in [-1, 1]` over the step ending at sample k (telemetry of
:class:`softarm.backends.base.Measurement`), sampled every ``dt_s``. A sample is *fully open*
when the command was saturated over the whole step ending at k and over the one before
(:math:`|v_{X,k}|, |v_{X,k-1}| \ge` ``full_open``, same sign: the spool had opened before the
interval began). Over such an interval the pressure moves at the valve's capacity, so

.. math::

    r_k = \frac{|p_{X,k} - p_{X,k-1}|}{\Delta t}, \qquad
    \bar p_k = \tfrac12 (p_{X,k} + p_{X,k-1})

is one measurement of the rate limit at the level :math:`\bar p_k` (a secant of a smooth
:math:`\dot p(p)` equals it at a level inside the interval; the midpoint is exact to first
order). Filling samples have :math:`v > 0`, venting :math:`v < 0`.

Per bellows and direction a straight line :math:`r(p) = r_0 + r_1 (p - p_{ref})` is fitted by
least squares, then refitted once without the samples further than 3 robust standard deviations
(1.4826 × MAD) from it (the arm's motion couples volume changes into single samples). With fewer
than ``min_samples`` samples, or levels spanning less than ``min_span_bar``, the slope is not
identifiable: then the rate is the median (a constant line) if there are ``min_samples``,
else the prior line is kept (``source = "stated"``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from softarm.model.valve_rates import DIRECTIONS, RateLine, ValveRates

FloatArray = npt.NDArray[np.float64]


def fully_open_samples(
    p_bar: npt.ArrayLike, valve_command: npt.ArrayLike, dt_s: float, full_open: float = 0.999
) -> dict[str, list[tuple[FloatArray, FloatArray]]]:
    """Per direction and bellows the (levels [bar], rates [bar/s]) of the fully-open samples.

    ``p_bar`` and ``valve_command`` have shape (K, 3); rows with a non-finite value are skipped.
    """
    p = np.asarray(p_bar, dtype=float)
    v = np.asarray(valve_command, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or v.shape != p.shape:
        raise ValueError(f"p_bar, valve_command: shape (K, 3) each, got {p.shape}, {v.shape}")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    out: dict[str, list[tuple[FloatArray, FloatArray]]] = {d: [] for d in DIRECTIONS}
    ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(v), axis=1)
    good = ok[1:] & ok[:-1]
    for i in range(3):
        dp = np.diff(p[:, i]) / dt_s
        mid = 0.5 * (p[1:, i] + p[:-1, i])
        for d, sign in (("fill", 1.0), ("vent", -1.0)):
            sv = sign * v[:, i]
            sel = good & (sv[1:] >= full_open) & (sv[:-1] >= full_open) & (sign * dp > 0)
            out[d].append((mid[sel], sign * dp[sel]))
    return out


def fit_line(
    levels: FloatArray,
    rates: FloatArray,
    prior: RateLine,
    min_samples: int = 6,
    min_span_bar: float = 0.3,
) -> RateLine:
    """The rate line of one bellows and direction (module docstring)."""
    x, y = np.asarray(levels, float), np.asarray(rates, float)
    if x.size < min_samples:
        return prior
    ref = float(np.median(x))
    span = float(x.max() - x.min())
    for _ in range(2):
        if span >= min_span_bar and x.size >= min_samples:
            A = np.column_stack([np.ones_like(x), x - ref])
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        else:
            coef = np.array([np.median(y), 0.0])
        res = y - (coef[0] + coef[1] * (x - ref))
        sigma = 1.4826 * float(np.median(np.abs(res - np.median(res))))
        keep = np.abs(res) <= 3.0 * sigma if sigma > 0 else np.ones(x.size, bool)
        if keep.all():
            break
        x, y = x[keep], y[keep]
        span = float(x.max() - x.min()) if x.size else 0.0
    if x.size < min_samples or not coef[0] > 0:
        return prior
    res = y - (coef[0] + coef[1] * (x - ref))
    return RateLine(
        float(coef[0]),
        float(coef[1]),
        ref,
        (float(x.min()), float(x.max())),
        "identified",
        int(x.size),
        float(np.std(res, ddof=min(2, x.size - 1))) if x.size > 2 else 0.0,
    )


def estimate_valve_rates(
    p_bar: npt.ArrayLike,
    valve_command: npt.ArrayLike,
    dt_s: float,
    prior: ValveRates,
    *,
    full_open: float = 0.999,
    min_samples: int = 6,
    min_span_bar: float = 0.3,
    metadata: dict[str, Any] | None = None,
) -> ValveRates:
    """Identified :class:`ValveRates` from recorded pressures and valve commands (module docstring).

    Parameters
    ----------
    p_bar, valve_command : array_like, shape (K, 3)
        Measured bellows pressures [bar gauge] and mean valve commands [-1, 1] per sample.
    dt_s : float
        Sample period [s] (the 50 Hz outer period on the backend boundary).
    prior : ValveRates
        The stated rates, kept for any bellows and direction the data do not identify.
    """
    samples = fully_open_samples(p_bar, valve_command, dt_s, full_open)
    lines = {
        d: tuple(
            fit_line(x, y, prior.lines(d)[i], min_samples, min_span_bar)
            for i, (x, y) in enumerate(samples[d])
        )
        for d in DIRECTIONS
    }
    meta = {"source": "identified", "sample_period_s": dt_s, "full_open": full_open}
    meta |= metadata or {}
    return ValveRates(lines["fill"], lines["vent"], meta)  # type: ignore[arg-type]
