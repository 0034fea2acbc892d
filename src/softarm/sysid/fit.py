r"""Fit of the paper's third-order axis model to frequency-response points, inertia fixed.

Model (paper eq. (13)), :math:`J = (m + M/4) R_0^2` known from the weighed masses:

.. math::

    G(s) = \frac{\eta}{(T s + 1)(J s^2 + d s + k)}.

Written as :math:`G = b_0 / (a_3 \tilde s^3 + a_2 \tilde s^2 + a_1 \tilde s + 1)` in the scaled
variable :math:`\tilde s = s / \omega_0` (:math:`\omega_0` the geometric mean of the measured
angular frequencies), the coefficients are found in three stages:

1. Levy (1959): linear least squares on :math:`\hat G_k A(\tilde s_k) - b_0 = 0` with real and
   imaginary parts stacked, solved by QR;
2. Sanathanan–Koerner: the same equations divided by :math:`|A_{prev}(\tilde s_k)|`, iterated; the
   iterate with the lowest weighted output error is kept;
3. weighted output error: ``scipy.optimize.least_squares`` on
   :math:`r_k = (\hat G_k - G(i\omega_k))/\sigma_k` (real and imaginary parts, each of variance
   :math:`\sigma_k^2 = \operatorname{var}_k / 2`) in the log-parameters
   :math:`\log(\eta, T, d, k)` — positive by construction, within bounds.

Coefficients → parameters: the poles :math:`r_i` of :math:`A` give :math:`T = -1/r_{lag}`,
:math:`d = -J(r_a + r_b)`, :math:`k = J r_a r_b`, :math:`\eta = b_0 k`. With a complex pair the lag
pole is the real one. With three real poles (overdamped mechanics) all three assignments give the
*same* transfer function: the data cannot tell them apart. The choice is then made explicitly —
the assignment whose T is closest to ``prior_T`` if given, else the fastest pole as the actuator
lag — and the other assignments are returned as ``alternatives`` with ``ambiguous=True``.

Covariance: :math:`\Sigma_{\log} = (J_r^\top J_r)^{-1}` from the Jacobian of the weighted residual
at the optimum, mapped to (η, T, d, k) by the delta method :math:`\Sigma = D \Sigma_{\log} D`,
:math:`D = \operatorname{diag}(\theta)`. Goodness of fit :math:`\chi^2/\nu` with
:math:`\nu = 2K - 4` is ≈ 1 when the model and the variances are right.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares

from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.estimator import FrequencyPoint

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
PARAM_NAMES: tuple[str, str, str, str] = ("eta", "T", "d", "k")
DEFAULT_BOUNDS: tuple[float, float] = (1e-9, 1e9)


@dataclass(frozen=True)
class AxisFit:
    """Result of fitting one axis at one p̄.

    Attributes
    ----------
    params : AxisParams
        Estimates of η [N·m/bar], T [s], d [N·m·s/rad], k [N·m/rad].
    cov : ndarray
        4×4 covariance of (η, T, d, k) in their units (delta method from ``cov_log``).
    cov_log : ndarray
        4×4 covariance of (log η, log T, log d, log k).
    chi2 : float
        Weighted residual sum of squares at the optimum.
    dof : int
        Degrees of freedom ``2 K - 4``.
    inertia_kg_m2 : float
        The fixed J [kg·m²].
    ambiguous : bool
        Three real poles: ``alternatives`` give the same frequency response.
    alternatives : tuple of AxisParams
        The other pole assignments (empty unless ``ambiguous``).
    freq_hz, G, var : ndarray
        The data fitted.
    """

    params: AxisParams
    cov: FloatArray
    cov_log: FloatArray
    chi2: float
    dof: int
    inertia_kg_m2: float
    ambiguous: bool = False
    alternatives: tuple[AxisParams, ...] = ()
    freq_hz: FloatArray = field(default_factory=lambda: np.zeros(0))
    G: ComplexArray = field(default_factory=lambda: np.zeros(0, dtype=complex))
    var: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def gof(self) -> float:
        """Normalised residual χ²/ν (NaN when ν = 0)."""
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    @property
    def std(self) -> AxisParams:
        """Standard deviations of (η, T, d, k) as an :class:`AxisParams`."""
        return AxisParams(*np.sqrt(np.diag(self.cov)).tolist())

    def frf(self, freq_hz: npt.ArrayLike) -> ComplexArray:
        """Fitted :math:`G(i 2\\pi f)` at ``freq_hz`` [Hz]."""
        return lti.frf(self.params, self.inertia_kg_m2, 2j * np.pi * np.asarray(freq_hz))


def fit_axis(
    points: Sequence[FrequencyPoint],
    inertia_kg_m2: float,
    *,
    prior_T: float | None = None,
    n_sk: int = 20,
    bounds: tuple[float, float] = DEFAULT_BOUNDS,
    var_floor_rel: float = 1e-12,
    start: AxisParams | None = None,
) -> AxisFit:
    """Fit (η, T, d, k) to frequency points with J fixed (see module docstring).

    Parameters
    ----------
    points : sequence of FrequencyPoint
        At least 3 points (6 real equations for 4 parameters); ``G`` in rad/bar.
    inertia_kg_m2 : float
        J [kg·m²], > 0.
    prior_T : float, optional
        Expected actuator time constant [s], used only to resolve the overdamped ambiguity.
    n_sk : int
        Number of Sanathanan–Koerner iterations.
    bounds : (float, float)
        Common bounds on every parameter in its unit (applied in log space).
    var_floor_rel : float
        Variances below ``(var_floor_rel |G|)^2`` are raised to it (noise-free data).
    start : AxisParams, optional
        Start of the output-error stage (e.g. a fit of the same data with other weights); the
        linear stages are then skipped.

    Returns
    -------
    AxisFit
    """
    if not inertia_kg_m2 > 0:
        raise ValueError(f"inertia_kg_m2 must be > 0, got {inertia_kg_m2!r}")
    if len(points) < 3:
        raise ValueError(f"need at least 3 frequency points, got {len(points)}")
    f = np.array([p.freq_hz for p in points], dtype=float)
    g = np.array([p.G for p in points], dtype=complex)
    var = np.array([p.var for p in points], dtype=float)
    var = np.maximum(var, (var_floor_rel * np.abs(g)) ** 2)
    w = np.sqrt(2.0 / var)
    s = 2j * np.pi * f
    jj = inertia_kg_m2

    def cost(p: AxisParams) -> float:
        return float(np.sum((w * np.abs(g - lti.frf(p, jj, s))) ** 2))

    candidates = [start] if start is not None else _linear_candidates(s, g, w, jj, prior_T, n_sk)
    if not candidates:
        candidates = [_heuristic_start(f, g, jj)]
    start = min(candidates, key=cost)
    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    x0 = np.clip(np.log([start.eta, start.T, start.d, start.k]), lo + 1e-9, hi - 1e-9)

    def resid(x: FloatArray) -> FloatArray:
        e = w * (g - lti.frf(AxisParams(*np.exp(x)), jj, s))
        return np.concatenate([e.real, e.imag])

    sol = least_squares(
        resid, x0, bounds=(lo, hi), method="trf", x_scale="jac", ftol=1e-15, xtol=1e-15,
        gtol=1e-15, max_nfev=2000,
    )  # fmt: skip
    theta = np.exp(sol.x)
    params = AxisParams(*theta.tolist())
    jac = sol.jac
    cov_log = np.linalg.pinv(jac.T @ jac)
    cov = cov_log * np.outer(theta, theta)
    chi2 = float(np.sum(sol.fun**2))
    alts = _alternatives(params, jj)
    return AxisFit(
        params=params,
        cov=cov,
        cov_log=cov_log,
        chi2=chi2,
        dof=2 * len(points) - 4,
        inertia_kg_m2=jj,
        ambiguous=bool(alts),
        alternatives=tuple(alts),
        freq_hz=f,
        G=g,
        var=var,
    )


def linear_fit_cost(
    points: Sequence[FrequencyPoint], inertia_kg_m2: float, *, n_sk: int = 5, var_floor_rel: float
) -> float:
    r"""Weighted output error :math:`\sum_k w_k^2 |\hat G_k - G(i\omega_k)|^2` of the best linear
    (Levy, Sanathanan–Koerner) candidate, without the output-error stage; ``inf`` without a
    physical candidate. A cheap cost for searches over a parameter outside the model (e.g. a
    delay, :mod:`softarm.sysid.delay`); ``var_floor_rel`` as in :func:`fit_axis`.
    """
    f = np.array([p.freq_hz for p in points], dtype=float)
    g = np.array([p.G for p in points], dtype=complex)
    var = np.maximum(np.array([p.var for p in points], dtype=float), (var_floor_rel * abs(g)) ** 2)
    w = np.sqrt(2.0 / var)
    s = 2j * np.pi * f
    cands = _linear_candidates(s, g, w, inertia_kg_m2, None, n_sk)
    costs = [float(np.sum((w * np.abs(g - lti.frf(c, inertia_kg_m2, s))) ** 2)) for c in cands]
    return min(costs, default=math.inf)


def params_from_poles(
    poles: npt.ArrayLike, dc_gain: float, inertia_kg_m2: float, prior_T: float | None = None
) -> list[AxisParams]:
    """All physical (η, T, d, k) with these three poles and DC gain ``η/k``; chosen one first.

    Returns an empty list if a pole is not in the open left half plane. One entry when the poles
    are a real one and a complex pair; three (chosen first) when all are real.
    """
    r = np.asarray(poles, dtype=complex)
    if r.size != 3 or np.any(r.real >= 0) or not dc_gain > 0:
        return []
    jj = inertia_kg_m2
    is_real = np.abs(r.imag) <= 1e-9 * np.abs(r)
    out: list[AxisParams] = []
    for i in range(3):
        if not is_real[i]:
            continue
        rest = np.delete(r, i)
        if np.sum(is_real) == 1 and not np.isclose(rest[0], np.conj(rest[1])):
            continue
        d = float(-jj * np.real(rest.sum()))
        k = float(jj * np.real(rest.prod()))
        t = float(-1.0 / r[i].real)
        if d > 0 and k > 0:
            out.append(AxisParams(eta=dc_gain * k, T=t, d=d, k=k))
    if len(out) > 1:
        if prior_T is not None:
            out.sort(key=lambda p: abs(math.log(p.T / prior_T)))
        else:
            out.sort(key=lambda p: p.T)
    return out


def _alternatives(p: AxisParams, jj: float) -> list[AxisParams]:
    poles = np.roots(lti.denominator(p, jj))
    cands = params_from_poles(poles, p.eta / p.k, jj)
    return [c for c in cands if not math.isclose(c.T, p.T, rel_tol=1e-6)] if len(cands) > 1 else []


def _linear_candidates(
    s: ComplexArray, g: ComplexArray, w: FloatArray, jj: float, prior_T: float | None, n_sk: int
) -> list[AxisParams]:
    w0 = float(np.exp(np.mean(np.log(np.abs(s)))))
    st = s / w0
    weight = w.copy()
    out: list[AxisParams] = []
    for _ in range(n_sk + 1):
        # Unknowns (a3, a2, a1, b0): G (a3 st^3 + a2 st^2 + a1 st) - b0 = -G.
        cols = np.column_stack([g * st**3, g * st**2, g * st, -np.ones_like(g)])
        rows = np.vstack([cols.real, cols.imag]) * np.concatenate([weight, weight])[:, None]
        rhs = np.concatenate([-g.real, -g.imag]) * np.concatenate([weight, weight])
        scale = np.linalg.norm(rows, axis=0)
        scale[scale == 0] = 1.0
        q, rr = np.linalg.qr(rows / scale)
        try:
            coef = solve_triangular(rr, q.T @ rhs) / scale
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(coef)):
            break
        a3, a2, a1, b0 = coef
        poles = np.roots([a3, a2, a1, 1.0]) * w0
        out.extend(params_from_poles(poles, float(b0), jj, prior_T)[:1])
        den = np.abs(a3 * st**3 + a2 * st**2 + a1 * st + 1.0)
        if np.any(den == 0):
            break
        weight = w / den
    return out


def _heuristic_start(f: FloatArray, g: ComplexArray, jj: float) -> AxisParams:
    """Rough start from the DC level and the resonance peak (used if the linear stage fails)."""
    i_pk = int(np.argmax(np.abs(g)))
    wp = 2 * np.pi * f[i_pk]
    k = jj * wp**2
    eta = abs(g[int(np.argmin(f))]) * k
    d = max(eta / (abs(g[i_pk]) * wp), 1e-6)
    return AxisParams(eta=eta, T=1.0 / (20 * np.pi * float(np.max(f))), d=d, k=k)
