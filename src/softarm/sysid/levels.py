r"""Fits of all p̄ levels of one axis with one model-error floor and one frequency set.

The estimator's variances describe measurement noise only. When the third-order structure cannot
follow the data to that precision (unmodelled dynamics: flexible modes, pneumatics,
viscoelasticity) the noise-only weights make χ²/ν ≫ 1 and let a few very precise points dominate.
A relative floor :math:`\operatorname{var}_k \leftarrow \max(\operatorname{var}_k,
(\varepsilon |\hat G_k|)^2)` (``fit_axis``'s ``var_floor_rel``) turns the fit into a
relative-error fit where the noise is small.

The misfit is a property of the arm, not of one stiffness level, so both decisions are taken for
all levels of an axis together (deciding them level by level let one level keep a different
frequency set and give an outlying k):

* **one floor ε per axis** — ε = 0 when the pooled :math:`\sum_j \chi^2_j / \sum_j \nu_j` is
  within the ``p_accept`` quantile of the χ² distribution, else the ε that makes it 1 (to 1 %);
* **one frequency set per axis** — a frequency whose pooled normalised residual
  :math:`Z_f = \sum_j z_{jf}^2`, :math:`z_{jf}^2 = 2|\hat G_{jf} - G_j|^2/\operatorname{var}_{jf}`
  (χ² with 2 degrees of freedom per level that measured it) exceeds the Bonferroni quantile
  :math:`1 - p_{outlier}/K` is outside what the structure describes (e.g. near a flexible mode):
  the worst is dropped from *every* level and all levels are refitted, keeping at least
  ``min_keep_fraction`` of the frequencies and 3 points per level. Pooling the levels also gives
  the test the power to see a misfit that is moderate at each level but the same at all.
  Frequencies up to the first one above the magnitude peak of a level (``protect_peak``) are
  never dropped: without the resonance and a point beyond it k and d are not determined.

Frequencies of different levels are matched after rounding to ``freq_digits`` significant digits
(recorded data may use different frequency sets per level; a frequency measured at only some
levels is tested with the levels that have it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from softarm.model.params import AxisParams
from softarm.sysid.estimator import FrequencyPoint
from softarm.sysid.fit import AxisFit, fit_axis


def freq_key(freq_hz: float, digits: int = 6) -> float:
    """Frequency rounded to ``digits`` significant digits (matching across levels)."""
    return float(f"{freq_hz:.{digits}g}")


def fit_levels(
    points: Mapping[float, Sequence[FrequencyPoint]],
    inertia_kg_m2: float,
    *,
    prior_T: float | None = None,
    model_error_rel: float | str | None = "auto",
    p_accept: float = 0.999,
    p_outlier: float = 0.01,
    min_keep_fraction: float = 0.6,
    freq_digits: int = 6,
    protect_peak: bool = True,
    fitter: Callable[..., AxisFit] = fit_axis,
) -> tuple[dict[float, AxisFit], float, list[float]]:
    """Fit every level of one axis with a common floor ε and a common frequency set.

    Parameters
    ----------
    points : mapping
        ``points[pbar_bar]`` → frequency points of that level (levels with < 3 are skipped).
    inertia_kg_m2 : float
        The fixed J [kg·m²].
    prior_T : float, optional
        Expected actuator lag [s] (overdamped ambiguity).
    model_error_rel : float, "auto" or None
        A fixed ε; ``None`` (noise weights only, nothing dropped); ``"auto"`` (module docstring).
    p_accept, p_outlier, min_keep_fraction : float
        χ² acceptance quantile, outlier family-wise level, least fraction of frequencies kept.
    freq_digits : int
        Significant digits for matching frequencies across levels.
    protect_peak : bool
        Keep every frequency up to the first above each level's magnitude peak.
    fitter : callable
        The fit of one level, ``fit_axis``'s signature (e.g. a partial of
        :func:`softarm.sysid.lag.fit_axis_lag` for a fixed or prior T).

    Returns
    -------
    fits, eps, dropped
        ``fits[pbar]`` → :class:`AxisFit`, the floor ε, and the dropped frequencies [Hz] (keys).
    """
    levels = {pb: list(p) for pb, p in points.items() if len(p) >= 3}
    if not levels:
        return {}, 0.0, []
    if model_error_rel is None or not isinstance(model_error_rel, str):
        eps = 0.0 if model_error_rel is None else float(model_error_rel)
        floor = eps if eps > 0 else 1e-12
        fits = {pb: fitter(p, inertia_kg_m2, prior_T=prior_T, var_floor_rel=floor)
                for pb, p in levels.items()}  # fmt: skip
        return fits, eps, []
    if model_error_rel != "auto":
        raise ValueError(
            f"model_error_rel must be a number, None or 'auto', got {model_error_rel!r}"
        )
    from scipy.stats import chi2

    def key(p: FrequencyPoint) -> float:
        return freq_key(p.freq_hz, freq_digits)

    all_keys = {key(p) for pts in levels.values() for p in pts}
    n_min = max(4, math.ceil(min_keep_fraction * len(all_keys)))
    protected = max(_first_above_peak(pts) for pts in levels.values()) if protect_peak else 0.0
    dropped: list[float] = []
    while True:
        kept = {pb: [p for p in pts if key(p) not in dropped] for pb, pts in levels.items()}
        fits, eps = _pooled_floor(kept, inertia_kg_m2, prior_T, p_accept, fitter)
        z_sum: dict[float, float] = {}
        z_cnt: dict[float, int] = {}
        for pb, fit in fits.items():
            z2 = 2.0 * np.abs(fit.G - fit.frf(fit.freq_hz)) ** 2 / fit.var
            for p, z in zip(kept[pb], z2, strict=True):
                z_sum[key(p)] = z_sum.get(key(p), 0.0) + float(z)
                z_cnt[key(p)] = z_cnt.get(key(p), 0) + 1
        n_keys = len(z_sum)
        pval = {f: float(chi2.sf(z_sum[f], 2 * z_cnt[f])) for f in z_sum}
        free = [f for f in pval if f > freq_key(protected, freq_digits)]
        if not free:
            return fits, eps, sorted(dropped)
        worst = min(free, key=lambda f: pval[f])
        room = n_keys - 1 >= n_min and all(
            sum(key(p) != worst for p in pts) >= 3 for pts in kept.values()
        )
        if not room or pval[worst] >= p_outlier / n_keys:
            return fits, eps, sorted(dropped)
        dropped.append(worst)


def _first_above_peak(points: Sequence[FrequencyPoint]) -> float:
    """The first measured frequency above the magnitude peak [Hz] (the peak if it is the last)."""
    pts = sorted(points, key=lambda p: p.freq_hz)
    i = int(np.argmax([abs(p.G) for p in pts]))
    return pts[min(i + 1, len(pts) - 1)].freq_hz


def _pooled_floor(
    levels: Mapping[float, Sequence[FrequencyPoint]],
    jj: float,
    prior_T: float | None,
    p_accept: float,
    fitter: Callable[..., AxisFit] = fit_axis,
) -> tuple[dict[float, AxisFit], float]:
    from scipy.stats import chi2

    starts: dict[float, AxisParams] = {}

    def fit_all(eps: float) -> tuple[dict[float, AxisFit], float, int]:
        # Warm start from the previous weights' optimum (the linear stages once per level).
        fits = {pb: fitter(p, jj, prior_T=prior_T, var_floor_rel=eps, start=starts.get(pb))
                for pb, p in levels.items()}  # fmt: skip
        starts.update({pb: f.params for pb, f in fits.items()})
        return fits, sum(f.chi2 for f in fits.values()), sum(f.dof for f in fits.values())

    base, c2, dof = fit_all(1e-12)
    if dof <= 0 or c2 <= chi2.ppf(p_accept, dof):
        return base, 0.0
    # Fixed point ε ← ε √(χ²/ν): exact when every variance is floored and the optimum does not
    # move; from the RMS relative residual it meets χ²/ν = 1 ± 1 % in a few steps. Bisection in
    # log ε on [1e-4, 1] is the fall-back.
    rel = np.concatenate([np.abs(f.G - f.frf(f.freq_hz)) / np.abs(f.G) for f in base.values()])
    eps = float(np.clip(np.sqrt(np.mean(rel**2)), 1e-4, 1.0))
    for _ in range(10):
        fits, c2, dof = fit_all(eps)
        if abs(c2 / dof - 1.0) <= 0.01:
            return fits, eps
        eps = float(np.clip(eps * math.sqrt(c2 / dof), 1e-4, 1.0))
    lo, hi = math.log(1e-4), 0.0
    best, _, _ = fit_all(1.0)
    for _ in range(12):  # log-width 9.2 / 2^12: ε to 0.2 %
        mid = 0.5 * (lo + hi)
        fits, c2, dof = fit_all(math.exp(mid))
        if c2 > dof:
            lo = mid
        else:
            hi, best = mid, fits
    return best, math.exp(hi)
