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
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from softarm.model.lpv import PARAM_UNITS, LPVModel
from softarm.model.params import AXES, Axis, inertia
from softarm.model.plausibility import ImplausibleModelError, check_model
from softarm.sysid.csvdata import Segment
from softarm.sysid.delay import DelayEstimate, compensate, resolve_transport_delay
from softarm.sysid.estimator import FrequencyPoint, correlate, samples_per_period, sine_fit
from softarm.sysid.fit import AxisFit, fit_axis
from softarm.sysid.lag import fit_axis_lag
from softarm.sysid.levels import fit_levels
from softarm.sysid.lpv_fit import PolyFit, fit_lpv
from softarm.sysid.quality import assess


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
    max_measure_periods: int | None = None,
) -> FrequencyPoint:
    """Estimate one frequency point of ``axis`` from a segment (settling rule in module doc).

    Samples whose angle is not finite (motion-capture dropouts) are removed first; the record is
    then non-uniform and the sine fit is used. ``max_measure_periods`` (optional) caps the
    averaged window to the last periods: ``n_discard >= n_total - max_measure_periods``.
    """
    t, u, y = seg.t_s, seg.input(axis), seg.output(axis)
    ok = np.isfinite(y)
    if not np.all(ok):
        t, u, y = t[ok], u[ok], y[ok]
    dt = np.diff(t)
    med = float(np.median(dt))
    uniform = bool(np.all(np.abs(dt - med) <= 1e-6 * med)) and bool(np.all(ok))
    n_p = samples_per_period(1.0 / med, seg.freq_hz, rtol=1e-6) if uniform else None
    kw: dict[str, Any] = {"zoh_rate_hz": zoh_rate_hz, "delay_s": delay_s}
    if n_p is not None:
        fs = seg.freq_hz * n_p  # exact snapped rate: removes round-off of the logged time stamps
        n_total = t.size // n_p

        def est(nd: int) -> FrequencyPoint:
            return correlate(u, y, fs, seg.freq_hz, n_discard_periods=nd, **kw)
    else:
        span = float(t[-1] - t[0]) + med
        n_total = math.floor(span * seg.freq_hz * (1 + 1e-9) + 1e-9)

        def est(nd: int) -> FrequencyPoint:
            return sine_fit(t, u, y, seg.freq_hz, n_discard_periods=nd, **kw)

    first = min_discard_periods
    if max_measure_periods is not None:
        first = max(first, n_total - max_measure_periods)
    nd = min(first, max(n_total - min_measure_periods, 0))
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
    T_fixed: float | None = None,
    T_prior: float | None = None,
    T_prior_rel_std: float = 0.5,
    max_degree: int = 2,
    pbar_range_bar: tuple[float, float] | None = None,
    pbar_decimals: int = 6,
    max_measure_periods: int | None = None,
    model_error_rel: float | str | None = "auto",
    check: bool = True,
    transport_delay_s: float | None = 0.0,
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
        ZOH and transport-delay corrections passed to the estimator, for segments whose
        ``timing`` is None (a recording's own timing, :mod:`softarm.sysid.hold`, takes precedence).
    prior_T : float, optional
        Expected actuator lag [s] to resolve the overdamped ambiguity.
    T_fixed, T_prior, T_prior_rel_std : float, optional
        Actuator lag held fixed [s], or a log-normal prior on it (:mod:`softarm.sysid.lag`).
    max_degree : int
        Highest polynomial degree in p̄.
    pbar_range_bar : (float, float), optional
        Range of validity of the model (default: span of the data).
    pbar_decimals : int
        p̄ values are grouped after rounding to this many decimals [bar].
    max_measure_periods : int, optional
        Average at most the last this many periods of each segment (see
        :func:`estimate_segment`).
    model_error_rel : float, "auto" or None
        Relative model-error floor on the variances (see :func:`fit_with_model_error`).
    transport_delay_s : float or None
        The arm's transport delay τ [s] if known (stated; 0 by default), or None: estimated
        from the phase (:mod:`softarm.sysid.delay`; a τ below half a hold period stays in T).
        The points and fits are of the data with τ removed; the model carries τ.
    check : bool
        Run the plausibility gate of :func:`softarm.model.plausibility.check_model` on the model,
        with the data checks (T resolvable from the lowest frequency, gain at the lowest
        frequency of each level). Off only to inspect a rejected model.

    Returns
    -------
    IdentificationResult
        ``summary["quality"]`` is the quality verdict of :func:`softarm.sysid.quality.assess`.

    Raises
    ------
    ImplausibleDataError
        The low-frequency phase of an axis contradicts the model's sign (see :func:`check_sign`).
    ImplausibleModelError
        The identified model fails the plausibility gate; its ``model`` attribute holds the
        rejected model (a caller may write it, e.g. as ``model_rejected.json``).
    """
    if not segments:
        raise ValueError("no segments to identify from")
    jj = inertia(0.0, link_mass_kg, radius_m)
    points: dict[Axis, dict[float, list[FrequencyPoint]]] = {ax: {} for ax in AXES}
    for seg in segments:
        pb = round(seg.pbar_bar, pbar_decimals)
        zoh, dly = seg.timing if seg.timing is not None else (zoh_rate_hz, delay_s)
        for ax in seg.axes:
            pt = estimate_segment(
                seg, ax, min_discard_periods=min_discard_periods,
                min_measure_periods=min_measure_periods, zoh_rate_hz=zoh, delay_s=dly,
                max_measure_periods=max_measure_periods,
            )  # fmt: skip
            points[ax].setdefault(pb, []).append(pt)
    check_sign(points, segments, pbar_decimals)
    hold_hz = next((s.timing[0] for s in segments if s.timing is not None), zoh_rate_hz)
    delay = resolve_transport_delay(points, jj, transport_delay_s, hold_hz)
    points = compensate(points, delay.delay_s) if delay.delay_s > 0 else points
    fits: dict[Axis, dict[float, AxisFit]] = {ax: {} for ax in AXES}
    model_err: dict[Axis, float] = {}
    dropped: dict[Axis, list[float]] = {}
    fitter = partial(
        fit_axis_lag, T_fixed=T_fixed, T_prior=T_prior, T_prior_rel_std=T_prior_rel_std
    )
    for ax in AXES:
        for pb in points[ax]:
            points[ax][pb] = sorted(points[ax][pb], key=lambda p: p.freq_hz)
        fits[ax], model_err[ax], dropped[ax] = fit_levels(
            points[ax], jj, prior_T=prior_T, model_error_rel=model_error_rel, fitter=fitter
        )
    model: LPVModel | None = None
    polys: dict[Axis, dict[str, PolyFit]] = {}
    if all(fits[ax] for ax in AXES):
        model, polys = fit_lpv(
            fits, link_mass_kg, radius_m, pbar_range_bar=pbar_range_bar, max_degree=max_degree,
        )  # fmt: skip
        model = replace(model, transport_delay_s=delay.delay_s, transport_delay_std_s=delay.std_s)
        if check:
            _gate(model, points, delay)
    summary = _summary(points, fits, polys)
    summary["transport_delay"] = delay.as_dict()
    for ax in AXES:
        summary[ax]["model_error_rel"] = model_err[ax]
        summary[ax]["dropped_freq_hz"] = dropped[ax]
        for entry in summary[ax]["levels"]:
            entry["model_error_rel"] = model_err[ax] if entry["pbar_bar"] in fits[ax] else math.nan
    res = IdentificationResult(points, fits, model, polys, jj, summary)
    if model is not None:
        summary["quality"] = assess(
            res, T_stated=T_fixed is not None or T_prior is not None
        ).as_dict()
    return res


class ImplausibleDataError(ValueError):
    """Recorded data contradict the model structure (e.g. an inverted sign); one-line message."""


def check_sign(
    points: dict[Axis, dict[float, list[FrequencyPoint]]],
    segments: Sequence[Segment],
    pbar_decimals: int = 6,
) -> None:
    r"""Refuse data whose low-frequency phase contradicts the model's sign.

    The structure :math:`G = \eta / ((T s + 1)(J s^2 + d s + k))` with η, T, d, k > 0 has no zeros:
    its phase falls monotonically from 0 at DC, and below the resonance it lies in (−180°, 0°)
    (at most −90° from the lag and −90° from the spring-mass part). A Δp (or angle) column
    recorded with the opposite sign adds 180°: at the lowest frequency of a level — which the
    stepped sine places well below the resonance (the design starts a decade below it) — the
    phase is then in (0°, 180°). A phase above +90° by more than two standard deviations cannot
    come from the structure with positive gain, so it is an error naming the column.
    """
    for ax in AXES:
        for pb, pts in points[ax].items():
            p0 = min(pts, key=lambda p: p.freq_hz)
            phase = math.degrees(np.angle(p0.G))
            sd = math.degrees(p0.std / (math.sqrt(2.0) * abs(p0.G))) if abs(p0.G) > 0 else 0.0
            if phase - 2 * sd <= 90.0:
                continue
            seg = next((s for s in segments if ax in s.axes and s.freq_hz == p0.freq_hz
                        and round(s.pbar_bar, pbar_decimals) == pb), None)  # fmt: skip
            where = f"line {seg.first_line}: " if seg is not None and seg.first_line else ""
            raise ImplausibleDataError(
                f"{where}dp_{ax}_bar: the sign looks inverted: {ax}_deg responds to dp_{ax}_bar at "
                f"pbar = {pb:g} bar, {p0.freq_hz:g} Hz (the lowest frequency) with phase "
                f"{phase:+.0f}° ± {2 * sd:.0f}°, but a positive Δp must tilt {ax} positive (phase "
                f"within (-180°, 0°) below the resonance, about 180° away); flip the sign of "
                f"dp_{ax}_bar (or of {ax}_deg)"
            )


def _gate(
    model: LPVModel,
    points: dict[Axis, dict[float, list[FrequencyPoint]]],
    delay: DelayEstimate | None = None,
) -> None:
    r"""Plausibility gate with the data checks; the rejected model rides on the exception.

    The model already carries its transport delay τ (a rejected ``model_rejected.json`` shows
    the τ the fits were made with); with ``delay`` the message names τ, its σ and its source
    (the points were compensated by :math:`e^{i\omega\tau}` before the fits).
    """
    lowest = {ax: {pb: (min(pts, key=lambda p: p.freq_hz).freq_hz,
                        min(pts, key=lambda p: p.freq_hz).G) for pb, pts in points[ax].items()}
              for ax in AXES}  # fmt: skip
    f_min = {ax: min(f for f, _ in lowest[ax].values()) for ax in AXES}
    try:
        check_model(model, source="identification", lowest=lowest, f_min_hz=f_min)
    except ImplausibleModelError as exc:
        if delay is not None:
            raw = f", raw estimate {delay.estimate_s:.4g} s" if delay.delay_s == 0 else ""
            err = ImplausibleModelError(
                f"{exc} (fitted with transport delay τ = {delay.delay_s:.4g} ± "
                f"{delay.std_s:.2g} s, {delay.source}{raw})"
            )
            err.model = model
            raise err from None
        exc.model = model
        raise


def fit_with_model_error(
    points: Sequence[FrequencyPoint],
    inertia_kg_m2: float,
    *,
    prior_T: float | None = None,
    model_error_rel: float | str | None = "auto",
    p_accept: float = 0.999,
    p_outlier: float = 0.01,
    min_keep_fraction: float = 0.6,
) -> tuple[AxisFit, float]:
    r"""Fit with a relative model-error floor on the point variances, trimming outliers.

    The estimator's variances describe measurement noise only. When the structure cannot follow
    the data to that precision (unmodelled dynamics: flexible modes, pneumatics, viscoelasticity)
    the noise-only weights make χ²/ν ≫ 1 and let a few very precise points dominate. The floor
    :math:`\operatorname{var}_k \leftarrow \max(\operatorname{var}_k, (\varepsilon |\hat G_k|)^2)`
    (``fit_axis``'s ``var_floor_rel``) turns the fit into a relative-error fit where the noise is
    small. ``model_error_rel``: a number ε; ``None`` (noise weights only); or ``"auto"``: ε = 0
    when χ²/ν is within the ``p_accept`` quantile of the χ² distribution, else the ε that makes
    χ²/ν = 1 (bisection in log ε on [1e-4, 1]), so the reported covariances include the model
    error. With ``"auto"`` a point whose normalised residual
    :math:`z_k^2 = 2|\hat G_k - G_k|^2 / \operatorname{var}_k` (χ² with 2 degrees of freedom)
    exceeds the Bonferroni quantile :math:`1 - p_{outlier}/K` is outside what the structure can
    describe (e.g. a flexible mode): the worst is dropped and the fit repeated, keeping at least
    ``min_keep_fraction`` of the points. The dropped frequencies are those missing from
    ``AxisFit.freq_hz``. Returns the fit and ε.
    """
    pts = list(points)
    if model_error_rel is None:
        return fit_axis(pts, inertia_kg_m2, prior_T=prior_T), 0.0
    if not isinstance(model_error_rel, str):
        eps = float(model_error_rel)
        return fit_axis(pts, inertia_kg_m2, prior_T=prior_T, var_floor_rel=eps), eps
    if model_error_rel != "auto":
        raise ValueError(
            f"model_error_rel must be a number, None or 'auto', got {model_error_rel!r}"
        )
    from scipy.stats import chi2

    n_min = max(4, math.ceil(min_keep_fraction * len(pts)))
    while True:
        fit, eps = _auto_floor(pts, inertia_kg_m2, prior_T, p_accept)
        z2 = 2.0 * np.abs(fit.G - fit.frf(fit.freq_hz)) ** 2 / fit.var
        worst = int(np.argmax(z2))
        if len(pts) <= n_min or z2[worst] <= chi2.ppf(1.0 - p_outlier / len(pts), 2):
            return fit, eps
        pts.pop(worst)


def _auto_floor(
    pts: Sequence[FrequencyPoint], jj: float, prior_T: float | None, p_accept: float
) -> tuple[AxisFit, float]:
    from scipy.stats import chi2

    base = fit_axis(pts, jj, prior_T=prior_T)
    if base.dof <= 0 or base.gof <= chi2.ppf(p_accept, base.dof) / base.dof:
        return base, 0.0
    lo, hi = math.log(1e-4), 0.0
    best = fit_axis(pts, jj, prior_T=prior_T, var_floor_rel=1.0)
    for _ in range(16):
        mid = 0.5 * (lo + hi)
        f = fit_axis(pts, jj, prior_T=prior_T, var_floor_rel=math.exp(mid))
        if f.gof > 1.0:
            lo = mid
        else:
            hi, best = mid, f
    return best, math.exp(hi)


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
