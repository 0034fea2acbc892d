r"""The axis fit with the actuator lag T fixed, or with a prior on T.

The lag is the hardest of the four parameters to see: with :math:`\omega_{max} T \ll 1` it only
adds a small phase near the top of the band, and on an overdamped arm its assignment among three
real poles is ambiguous (:mod:`softarm.sysid.fit`). Two ways to bring in what is known about the
valves and lines:

* **fixed T**: the output-error fit runs in :math:`\log(\eta, d, k)` only; T's variance is set to
  :math:`(10^{-9} T)^2` so that the polynomial in p̄ reproduces it as a constant and the model
  reports no uncertainty that was not estimated; ν = 2K − 3;
* **prior on T**: one more weighted residual :math:`(\log T - \log T_0) / \sigma` joins the
  output error, σ the stated relative standard deviation (:math:`\operatorname{std}\log T \approx
  \operatorname{std} T / T`). This is the maximum a-posteriori estimate under a log-normal prior;
  the covariance from its Jacobian includes the prior. χ² and ν count the data only.

Both resolve the overdamped ambiguity (the assignment nearest the stated T is taken).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.estimator import FrequencyPoint
from softarm.sysid.fit import DEFAULT_BOUNDS, AxisFit, fit_axis

FloatArray = npt.NDArray[np.float64]


def fit_axis_lag(
    points: Sequence[FrequencyPoint],
    inertia_kg_m2: float,
    *,
    T_fixed: float | None = None,
    T_prior: float | None = None,
    T_prior_rel_std: float = 0.5,
    prior_T: float | None = None,
    var_floor_rel: float = 1e-12,
    start: AxisParams | None = None,
    bounds: tuple[float, float] = DEFAULT_BOUNDS,
) -> AxisFit:
    """:func:`softarm.sysid.fit.fit_axis` with T fixed (``T_fixed``) or under a prior.

    Parameters
    ----------
    points, inertia_kg_m2, var_floor_rel, start, bounds
        As for :func:`~softarm.sysid.fit.fit_axis`.
    T_fixed : float, optional
        T [s] held fixed.
    T_prior, T_prior_rel_std : float, optional
        Centre [s] and relative standard deviation of a log-normal prior on T.
    prior_T : float, optional
        Only for the overdamped assignment when neither is given.

    Returns
    -------
    AxisFit
        ``ambiguous`` is False (the stated T chose the assignment).
    """
    anchor = T_fixed if T_fixed is not None else T_prior
    base = fit_axis(points, inertia_kg_m2, prior_T=anchor or prior_T,
                    var_floor_rel=var_floor_rel, start=start)  # fmt: skip
    if anchor is None:
        return base
    f, g, var, jj = base.freq_hz, base.G, base.var, inertia_kg_m2
    w, s = np.sqrt(2.0 / var), 2j * np.pi * f
    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    p0 = base.params
    free = [0, 2, 3] if T_fixed is not None else [0, 1, 2, 3]

    def theta(x: FloatArray) -> FloatArray:
        full = np.full(4, math.log(anchor))
        full[free] = x
        return np.exp(full)

    def resid(x: FloatArray) -> FloatArray:
        e = w * (g - lti.frf(AxisParams(*theta(x)), jj, s))
        r = [e.real, e.imag]
        if T_fixed is None:
            r.append(np.array([(x[1] - math.log(anchor)) / T_prior_rel_std]))
        return np.concatenate(r)

    x0 = np.log([p0.eta, p0.T if T_fixed is None else anchor, p0.d, p0.k])[free]
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    tol = {"ftol": 1e-15, "xtol": 1e-15, "gtol": 1e-15, "max_nfev": 2000}
    sol = least_squares(resid, x0, bounds=(lo, hi), method="trf", x_scale="jac", **tol)
    th = theta(sol.x)
    cov_log = np.zeros((4, 4))
    cov_log[np.ix_(free, free)] = np.linalg.pinv(sol.jac.T @ sol.jac)
    if T_fixed is not None:
        cov_log[1, 1] = 1e-18
    chi2 = float(np.sum(sol.fun[: 2 * f.size] ** 2))
    return AxisFit(
        params=AxisParams(*th.tolist()),
        cov=cov_log * np.outer(th, th),
        cov_log=cov_log,
        chi2=chi2,
        dof=2 * f.size - len(free),
        inertia_kg_m2=jj,
        freq_hz=f,
        G=g,
        var=var,
    )
