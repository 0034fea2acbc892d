r"""Polynomials in p̄ for η, T, d, k per axis, and the resulting :class:`LPVModel`.

For one parameter with estimates :math:`y_j \pm \sigma_j` at stiffness levels :math:`\bar p_j`
(:math:`j = 1..n`), a polynomial of degree :math:`q \le \min(2, n-1)` in ascending powers is fitted
by weighted least squares,

.. math::

    \hat c = (V^\top W V)^{-1} V^\top W y, \quad W = \operatorname{diag}(\sigma_j^{-2}), \quad
    \Sigma_c = s^2 (V^\top W V)^{-1}, \quad s^2 = \max\bigl(1, \chi^2 / (n - q - 1)\bigr),

(the Birge factor :math:`s^2` inflates the covariance when the scatter exceeds the reported
variances, never deflates it). The degree is chosen by weighted leave-one-out cross-validation
(PRESS), :math:`\mathrm{CV}_q = \frac1n \sum_j (y_j - \hat y_{-j})^2 / \sigma_j^2` with
:math:`\hat y_{-j}` the degree-q fit without point j: for an unbiased degree its expectation is
:math:`1 + \overline{\sigma^2_{\hat y_{-j}} / \sigma_j^2}`, which grows with q, so a higher degree
wins only when it removes a bias. With five points LOO alone over-fits often (a linear truth got
degree 2 in 18 % of 200 trials), so a parsimony margin is applied: the lowest degree whose score is
at most ``(1 + cv_rtol)`` times the smallest is taken (``cv_rtol = 1``: a higher degree must halve
the LOO error; 6 % over-fits in the same trials). The chosen polynomial must be positive on a
dense grid over the p̄ range; otherwise the next lower degree is tried and a warning recorded.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from softarm.model.lpv import PARAM_UNITS, AxisModel, LPVModel, ParamPolynomial
from softarm.model.params import AXES, Axis
from softarm.sysid.fit import AxisFit

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PolyFit:
    """Weighted polynomial fit of one parameter.

    Attributes
    ----------
    name : str
        Parameter name (``eta``, ``T``, ``d``, ``k``).
    coeffs : ndarray
        Coefficients in ascending powers of p̄ [bar].
    cov : ndarray
        Coefficient covariance (Birge-scaled, see module docstring).
    cv_scores : dict
        Weighted LOO score (PRESS / n) per candidate degree.
    warnings : tuple of str
        Positivity fall-backs and other notes.
    """

    name: str
    coeffs: FloatArray
    cov: FloatArray
    cv_scores: dict[int, float]
    warnings: tuple[str, ...] = ()

    @property
    def degree(self) -> int:
        """Chosen degree."""
        return int(self.coeffs.size - 1)

    def polynomial(self) -> ParamPolynomial:
        """As a :class:`ParamPolynomial` for the model."""
        cov = tuple(tuple(float(v) for v in row) for row in self.cov)
        return ParamPolynomial(tuple(float(c) for c in self.coeffs), cov)


def _wls(p: FloatArray, y: FloatArray, var: FloatArray, deg: int) -> tuple[FloatArray, FloatArray]:
    v = np.vander(p, deg + 1, increasing=True)
    sw = 1.0 / np.sqrt(var)
    q, r = np.linalg.qr(v * sw[:, None])
    coef = np.linalg.solve(r, q.T @ (y * sw))
    rinv = np.linalg.inv(r)
    cov = rinv @ rinv.T
    dof = p.size - deg - 1
    if dof > 0:
        chi2 = float(np.sum(((y - v @ coef) * sw) ** 2))
        cov = cov * max(1.0, chi2 / dof)
    return coef, cov


def _predict(coef: FloatArray, cov: FloatArray, p: float) -> tuple[float, float]:
    v = p ** np.arange(coef.size)
    return float(v @ coef), float(v @ cov @ v)


def fit_polynomial(
    pbar_bar: npt.ArrayLike,
    values: npt.ArrayLike,
    variances: npt.ArrayLike,
    *,
    pbar_range_bar: tuple[float, float] | None = None,
    max_degree: int = 2,
    cv_rtol: float = 1.0,
    n_grid: int = 401,
    name: str = "param",
) -> PolyFit:
    """Fit one parameter's polynomial in p̄ (degree by LOO cross-validation, positivity checked).

    Parameters
    ----------
    pbar_bar, values, variances : array_like
        Stiffness levels [bar], estimates and their variances (> 0).
    pbar_range_bar : (float, float), optional
        Range for the positivity check (default: span of ``pbar_bar``).
    max_degree : int
        Highest degree considered (also limited to ``n - 1``, and to ``n - 2`` for CV).
    cv_rtol : float
        Parsimony margin: scores up to ``(1 + cv_rtol)`` times the best count as ties and the lowest
        such degree wins.
    n_grid : int
        Points of the positivity grid.
    name : str
        Parameter name, for messages.

    Returns
    -------
    PolyFit
    """
    p = np.asarray(pbar_bar, dtype=float)
    y = np.asarray(values, dtype=float)
    var = np.asarray(variances, dtype=float)
    if not (p.shape == y.shape == var.shape) or p.ndim != 1 or p.size == 0:
        raise ValueError(f"{name}: pbar_bar, values, variances must be equal-length 1-D arrays")
    if not (np.all(np.isfinite(var)) and np.all(var > 0)):
        raise ValueError(f"{name}: variances must be finite and > 0")
    if np.unique(p).size != p.size:
        raise ValueError(f"{name}: duplicate pbar_bar values")
    n = p.size
    lo, hi = pbar_range_bar if pbar_range_bar is not None else (float(p.min()), float(p.max()))
    top = min(max_degree, n - 2) if n >= 2 else 0
    scores: dict[int, float] = {}
    for deg in range(top + 1):
        z2 = []
        for j in range(n):
            keep = np.arange(n) != j
            c, cv = _wls(p[keep], y[keep], var[keep], deg)
            pred, _ = _predict(c, cv, float(p[j]))
            z2.append((y[j] - pred) ** 2 / var[j])
        scores[deg] = float(np.mean(z2))
    if scores:
        best = min(scores.values())
        order = [d for d in sorted(scores) if scores[d] <= best * (1 + cv_rtol) + 1e-12]
        order += [d for d in sorted(scores, key=lambda d: scores[d]) if d not in order]
    else:
        order = [0]
    chosen = order[0]
    warnings: list[str] = []
    grid = np.linspace(lo, hi, n_grid)
    for deg in range(chosen, -1, -1):
        coef, cov = _wls(p, y, var, deg)
        vals = np.polynomial.polynomial.polyval(grid, coef)
        if np.all(vals > 0):
            return PolyFit(name, coef, cov, scores, tuple(warnings))
        i = int(np.argmin(vals))
        warnings.append(
            f"{name}: degree {deg} is not positive on [{lo}, {hi}] bar "
            f"(value {vals[i]:.3g} at pbar = {grid[i]:.3g}); falling back to degree {deg - 1}"
        )
    raise ValueError(f"{name}: no polynomial of degree <= {chosen} is positive on [{lo}, {hi}] bar")


def fit_lpv(
    fits: Mapping[Axis, Mapping[float, AxisFit]],
    link_mass_kg: float,
    radius_m: float,
    *,
    pbar_range_bar: tuple[float, float] | None = None,
    max_degree: int = 2,
    gravity_m_s2: float = 9.81,
    metadata: Mapping[str, Any] | None = None,
) -> tuple[LPVModel, dict[Axis, dict[str, PolyFit]]]:
    """Fit the polynomials of both axes and build the :class:`LPVModel`.

    Parameters
    ----------
    fits : mapping
        ``fits[axis][pbar_bar]`` → :class:`AxisFit` (variances from the diagonal of ``cov``).
    link_mass_kg, radius_m : float
        M [kg] and R0 [m].
    pbar_range_bar : (float, float), optional
        Range of validity (default: span of the identified p̄ over both axes).
    max_degree : int
        Highest polynomial degree (≤ 2 recommended with five levels).
    gravity_m_s2 : float
        Gravity [m/s²] stored in the model.
    metadata : mapping, optional
        Extra JSON-serialisable metadata.

    Returns
    -------
    model, polyfits
        The model and the per-axis, per-parameter :class:`PolyFit` (degrees, CV scores, warnings).
    """
    missing = [ax for ax in AXES if ax not in fits or not fits[ax]]
    if missing:
        raise ValueError(f"no fits for axis {missing[0]!r}")
    if pbar_range_bar is None:
        allp = [p for ax in AXES for p in fits[ax]]
        pbar_range_bar = (float(min(allp)), float(max(allp)))
        if pbar_range_bar[0] == pbar_range_bar[1]:
            pbar_range_bar = (pbar_range_bar[0] - 1e-6, pbar_range_bar[1] + 1e-6)
    polys: dict[Axis, dict[str, PolyFit]] = {}
    for ax in AXES:
        levels = sorted(fits[ax])
        polys[ax] = {}
        for i, name in enumerate(PARAM_UNITS):
            vals = [getattr(fits[ax][pb].params, name) for pb in levels]
            var = [float(fits[ax][pb].cov[i, i]) for pb in levels]
            polys[ax][name] = fit_polynomial(
                levels, vals, var, pbar_range_bar=pbar_range_bar, max_degree=max_degree,
                name=f"{ax}.{name}",
            )  # fmt: skip
    meta: dict[str, Any] = {
        "identification": {
            ax: {
                "pbar_bar": sorted(float(p) for p in fits[ax]),
                "degrees": {n: polys[ax][n].degree for n in PARAM_UNITS},
                "warnings": [w for n in PARAM_UNITS for w in polys[ax][n].warnings],
            }
            for ax in AXES
        }
    }
    meta.update(metadata or {})
    axes = {ax: AxisModel(**{n: polys[ax][n].polynomial() for n in PARAM_UNITS}) for ax in AXES}
    model = LPVModel(
        link_mass_kg=link_mass_kg,
        radius_m=radius_m,
        pbar_range_bar=pbar_range_bar,
        alpha=axes["alpha"],
        beta=axes["beta"],
        gravity_m_s2=gravity_m_s2,
        metadata=meta,
    )
    return model, polys
