"""Identification pipeline: segments → frequency points → per-p̄ fits → LPV model.

For every segment and every excited axis, the estimator runs on the applied Δp and the measured
angle: the correlation estimator when the samples are uniform and a period is an integer number of
samples, otherwise the least-squares sine fit (any logging rate, any jitter). Settling: at least
``min_discard_periods`` (paper: 4) leading periods are discarded, and one more at a time while the
drift flag fires and at least ``min_measure_periods`` remain. The points of each (axis, p̄) are
fitted with J = (0 + M/4) R0² (identification at m = 0), then the polynomials in p̄ are fitted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from softarm.model.lpv import PARAM_UNITS, LPVModel
from softarm.model.params import AXES, Axis, inertia
from softarm.sysid.csvdata import Segment
from softarm.sysid.estimator import FrequencyPoint, correlate, samples_per_period, sine_fit
from softarm.sysid.fit import AxisFit, fit_axis
from softarm.sysid.lpv_fit import PolyFit, fit_lpv


@dataclass(frozen=True)
class IdentificationResult:
    """Everything the identification produced.

    Attributes
    ----------
    points : dict
        ``points[axis][pbar_bar]`` → frequency points, sorted by frequency.
    fits : dict
        ``fits[axis][pbar_bar]`` → :class:`AxisFit`.
    model : LPVModel or None
        The LPV model (None unless both axes were identified).
    polyfits : dict
        ``polyfits[axis][param]`` → :class:`PolyFit` (empty without a model).
    inertia_kg_m2 : float
        J at m = 0 used in the fits [kg·m²].
    summary : dict
        Plain-data metrics (JSON-serialisable).
    """

    points: dict[Axis, dict[float, list[FrequencyPoint]]]
    fits: dict[Axis, dict[float, AxisFit]]
    model: LPVModel | None
    polyfits: dict[Axis, dict[str, PolyFit]] = field(default_factory=dict)
    inertia_kg_m2: float = math.nan
    summary: dict[str, Any] = field(default_factory=dict)


def estimate_segment(
    seg: Segment,
    axis: Axis,
    *,
    min_discard_periods: int = 4,
    min_measure_periods: int = 2,
    zoh_rate_hz: float | None = None,
    delay_s: float = 0.0,
) -> FrequencyPoint:
    """Estimate one frequency point of ``axis`` from a segment (settling rule in module doc)."""
    t, u, y = seg.t_s, seg.input(axis), seg.output(axis)
    dt = np.diff(t)
    med = float(np.median(dt))
    uniform = bool(np.all(np.abs(dt - med) <= 1e-6 * med))
    n_p = samples_per_period(1.0 / med, seg.freq_hz, rtol=1e-6) if uniform else None
    kw: dict[str, Any] = {"zoh_rate_hz": zoh_rate_hz, "delay_s": delay_s}
    if n_p is not None:
        fs = seg.freq_hz * n_p  # exact snapped rate: removes round-off of the logged time stamps
        n_total = t.size // n_p

        def est(nd: int) -> FrequencyPoint:
            return correlate(u, y, fs, seg.freq_hz, n_discard_periods=nd, **kw)
    else:
        n_total = math.floor(seg.n_periods * (1 + 1e-9))

        def est(nd: int) -> FrequencyPoint:
            return sine_fit(t, u, y, seg.freq_hz, n_discard_periods=nd, **kw)

    nd = min(min_discard_periods, max(n_total - min_measure_periods, 0))
    point = est(nd)
    while point.diagnostics.drift_flag and n_total - (nd + 1) >= min_measure_periods:
        nd += 1
        point = est(nd)
    return point


def identify(
    segments: Sequence[Segment],
    link_mass_kg: float,
    radius_m: float,
    *,
    min_discard_periods: int = 4,
    min_measure_periods: int = 2,
    zoh_rate_hz: float | None = None,
    delay_s: float = 0.0,
    prior_T: float | None = None,
    max_degree: int = 2,
    pbar_range_bar: tuple[float, float] | None = None,
    pbar_decimals: int = 6,
) -> IdentificationResult:
    """Identify the LPV model from recorded segments.

    Parameters
    ----------
    segments : sequence of Segment
        Stepped-sine segments (e.g. from :func:`softarm.sysid.csvdata.load_csv`).
    link_mass_kg, radius_m : float
        Weighed link mass M [kg] and radius R0 [m]; J = M R0² / 4 at m = 0.
    min_discard_periods, min_measure_periods : int
        Settling rule (see module docstring).
    zoh_rate_hz, delay_s
        ZOH and transport-delay corrections passed to the estimator.
    prior_T : float, optional
        Expected actuator lag [s] to resolve the overdamped ambiguity.
    max_degree : int
        Highest polynomial degree in p̄.
    pbar_range_bar : (float, float), optional
        Range of validity of the model (default: span of the data).
    pbar_decimals : int
        p̄ values are grouped after rounding to this many decimals [bar].

    Returns
    -------
    IdentificationResult
    """
    if not segments:
        raise ValueError("no segments to identify from")
    jj = inertia(0.0, link_mass_kg, radius_m)
    points: dict[Axis, dict[float, list[FrequencyPoint]]] = {ax: {} for ax in AXES}
    for seg in segments:
        pb = round(seg.pbar_bar, pbar_decimals)
        for ax in seg.axes:
            pt = estimate_segment(
                seg, ax, min_discard_periods=min_discard_periods,
                min_measure_periods=min_measure_periods, zoh_rate_hz=zoh_rate_hz, delay_s=delay_s,
            )  # fmt: skip
            points[ax].setdefault(pb, []).append(pt)
    fits: dict[Axis, dict[float, AxisFit]] = {ax: {} for ax in AXES}
    for ax in AXES:
        for pb in sorted(points[ax]):
            pts = sorted(points[ax][pb], key=lambda p: p.freq_hz)
            points[ax][pb] = pts
            if len(pts) >= 3:
                fits[ax][pb] = fit_axis(pts, jj, prior_T=prior_T)
    model: LPVModel | None = None
    polys: dict[Axis, dict[str, PolyFit]] = {}
    if all(fits[ax] for ax in AXES):
        model, polys = fit_lpv(
            fits, link_mass_kg, radius_m, pbar_range_bar=pbar_range_bar, max_degree=max_degree,
        )  # fmt: skip
    return IdentificationResult(points, fits, model, polys, jj, _summary(points, fits, polys))


def _summary(
    points: dict[Axis, dict[float, list[FrequencyPoint]]],
    fits: dict[Axis, dict[float, AxisFit]],
    polys: dict[Axis, dict[str, PolyFit]],
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for ax in AXES:
        levels = []
        for pb, pts in points[ax].items():
            entry: dict[str, Any] = {
                "pbar_bar": float(pb),
                "n_points": len(pts),
                "n_drift_flagged": sum(p.diagnostics.drift_flag for p in pts),
                "max_harmonic_2": float(np.nanmax([p.diagnostics.harmonic_2 for p in pts])),
                "min_snr_db": float(min(p.diagnostics.snr_db for p in pts)),
            }
            if pb in fits[ax]:
                f = fits[ax][pb]
                entry["gof"] = float(f.gof)
                entry["ambiguous"] = f.ambiguous
                entry["params"] = {n: float(getattr(f.params, n)) for n in PARAM_UNITS}
                entry["std"] = {n: float(getattr(f.std, n)) for n in PARAM_UNITS}
            levels.append(entry)
        out[ax] = {"levels": levels}
        if ax in polys:
            out[ax]["degrees"] = {n: polys[ax][n].degree for n in PARAM_UNITS}
            out[ax]["warnings"] = [w for n in PARAM_UNITS for w in polys[ax][n].warnings]
    return out
