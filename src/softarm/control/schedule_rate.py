r"""How fast the scheduled load may vary: the slowly-varying-parameter analysis.

Between grip events the plant's load m is fixed and the controller is scheduled on m̃_n (the
rate-limited estimate). The realised closed loop of an axis (plant, pressure lag, sample and
hold, controller: :func:`softarm.control.closed_loop.realised_closed_loop`) is then the
time-varying system :math:`x_{n+1} = A(\tilde m_n) x_n` (one step per controller period dt).

Frozen stability
    Every frozen :math:`A(\tilde m)` on the grid must be Schur stable, spectral radius
    :math:`\rho(\tilde m) < 1` (else :class:`ValueError`).

A Lyapunov function per scheduled load
    With :math:`\gamma(\tilde m) = \rho + g\,(1-\rho)` (``contraction_share`` g ∈ (0, 1)) and
    :math:`P(\tilde m) = L L^\top` solving :math:`(A/\gamma)^\top P (A/\gamma) - P = -I`, the
    frozen loop contracts in the P-norm by :math:`\gamma < 1` per step. Scaling A by γ (rather
    than solving :math:`A^\top P A - P = -I`) keeps P well conditioned on a lightly damped loop:
    the unscaled form makes the margin :math:`1/\lambda_{\max}(P)` tiny and the bound vacuous
    (3·10⁻⁷ kg/s on the default model).

Step norm and the certified rate
    One step from :math:`\tilde m` to :math:`\tilde m'` maps the :math:`P(\tilde m)`-norm to
    the :math:`P(\tilde m')`-norm with gain

    .. math::

        s(\tilde m, \tilde m') = \big\| L(\tilde m')^\top A(\tilde m)\, L(\tilde m)^{-\top}
        \big\|_2 , \qquad V_n = \|x_n\|^2_{P(\tilde m_n)} , \quad
        V_{n+1} \le s^2 V_n .

    If :math:`s < 1` for every pair with :math:`|\tilde m' - \tilde m| \le \delta` (checked at
    ±δ from every grid point, δ found by bisection), V decreases along every schedule whose
    per-step change is at most δ: the rate :math:`|d\tilde m/dt| \le \delta/dt` is certified.

Bounded variation
    A faster schedule that moves only a finite total amount (e.g. from the prior's upper end
    down to the estimate once per grip) is still exponentially stable: with
    :math:`f(\delta) = \max s` over the pairs δ apart,
    :math:`\|x_n\|_{P} \le \prod_k f(|\Delta\tilde m_k|)\,\|x_0\|_{P}`, so k steps of δ cost at
    most :math:`f(\delta)^k` of transient gain before the frozen contraction takes over.
    :func:`step_gain` returns f(δ).

The maxima run over the model's p̄ grid, the plant loads m and the scheduled loads
m̃ ≥ m − ``below_kg`` of the prior range. Only the identified model and the controller are used.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import scipy.linalg

from softarm.control.closed_loop import pbar_grid_bar, realised_closed_loop
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.model.params import AXES, Axis

Array = npt.NDArray[np.float64]


def _lyap_factor(A: Array, share: float) -> Array:
    """L with L Lᵀ = P, (A/γ)ᵀ P (A/γ) − P = −I, γ = ρ + share (1 − ρ)."""
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    g = rho + share * (1.0 - rho)
    P = scipy.linalg.solve_discrete_lyapunov((A / g).T, np.eye(A.shape[0]))
    return np.linalg.cholesky(0.5 * (P + P.T))


class _Grid:
    """Frozen loops A(m̃) and their Lyapunov factors over (axis, p̄, m, m̃)."""

    def __init__(
        self,
        model: LPVModelLike,
        config: FeedbackConfig,
        prior_kg: tuple[float, float],
        n_mass: int,
        pbar_levels: Sequence[float] | None,
        below_kg: float,
        share: float,
    ) -> None:
        if not 0.0 < share < 1.0:
            raise ValueError(f"contraction_share must lie in (0, 1), got {share!r}")
        self.model, self.config, self.share = model, config, share
        lo, hi = prior_kg
        self.hi = hi
        self.masses = np.linspace(lo, hi, n_mass)
        self.levels = pbar_grid_bar(model, 3) if pbar_levels is None else list(pbar_levels)
        self.below = below_kg
        self.cases = [(ax, pb, float(m)) for ax in AXES for pb in self.levels for m in self.masses]
        self._cache: dict[tuple[Axis, float, float, float], tuple[Array, Array]] = {}

    def lower(self, m: float) -> float:
        """Lowest scheduled load covered for plant load m [kg]."""
        return max(float(self.masses[0]), m - self.below)

    def loop(self, ax: Axis, pb: float, m: float, mc: float) -> tuple[Array, Array]:
        """(A, L) of the frozen loop; raises when it is not Schur stable."""
        key = (ax, pb, m, round(mc, 12))
        if key not in self._cache:
            A = realised_closed_loop(self.model, self.config, ax, pb, m, controller_mass_kg=mc).A
            rho = float(np.max(np.abs(np.linalg.eigvals(A))))
            if rho >= 1.0:
                raise ValueError(
                    f"closed loop of {ax} at p̄ {pb:.3f} bar, load {m:.3f} kg, "
                    f"scheduled {mc:.3f} kg is not stable (|λ| = {rho:.4f})"
                )
            self._cache[key] = (A, _lyap_factor(A, self.share))
        return self._cache[key]

    def scheduled(self, m: float) -> Array:
        """Grid of scheduled loads covered for plant load m."""
        lo = self.lower(m)
        return np.concatenate(([lo], self.masses[self.masses > lo + 1e-12]))

    def gain(self, delta: float) -> float:
        """f(δ): the largest step norm over the grid for a change of ±δ (module docstring)."""
        worst = 0.0
        for ax, pb, m in self.cases:
            lo = self.lower(m)
            for mc in self.scheduled(m):
                A, L = self.loop(ax, pb, m, float(mc))
                for mn in (mc - delta, mc + delta):
                    if mn < lo - 1e-12 or mn > self.hi + 1e-12:
                        continue
                    Ln = self.loop(ax, pb, m, float(mn))[1]
                    s = np.linalg.norm(Ln.T @ np.linalg.solve(L, A.T).T, 2)
                    worst = max(worst, float(s))
        return worst


def step_gain(
    model: LPVModelLike,
    config: FeedbackConfig,
    prior_kg: tuple[float, float],
    delta_kg: float,
    n_mass: int = 7,
    pbar_levels: Sequence[float] | None = None,
    below_kg: float = 0.015,
    contraction_share: float = 0.2,
) -> float:
    """f(δ): the worst one-step gain in the scheduled Lyapunov norms for a change of the
    scheduled load by ±``delta_kg`` [kg] per controller period (< 1: V decreases)."""
    grid = _Grid(model, config, prior_kg, n_mass, pbar_levels, below_kg, contraction_share)
    return grid.gain(delta_kg)


def rate_bound(
    model: LPVModelLike,
    config: FeedbackConfig,
    prior_kg: tuple[float, float],
    n_mass: int = 7,
    pbar_levels: Sequence[float] | None = None,
    below_kg: float = 0.015,
    contraction_share: float = 0.2,
    rel_tol: float = 0.02,
) -> float:
    """The certified bound on |dm̃/dt| [kg/s] over the prior range (module docstring): the
    largest per-step change δ with f(δ) < 1 (bisection to ``rel_tol``), divided by dt, for
    scheduled loads m̃ ≥ m − ``below_kg`` (the estimate's tolerance is 15 g; the two hold-off
    samples after a seal, scheduled at the prior's centre, are outside this grid for objects
    heavier than the centre + 15 g: docs/mass_estimation.md).

    Raises
    ------
    ValueError
        If a frozen closed loop on the grid is not Schur stable (no rate keeps it stable).
    """
    grid = _Grid(model, config, prior_kg, n_mass, pbar_levels, below_kg, contraction_share)
    span = float(prior_kg[1] - prior_kg[0])
    lo, hi = 0.0, span
    for ax, pb, m in grid.cases:  # frozen stability first, so that the error names the loop
        for mc in grid.scheduled(m):
            grid.loop(ax, pb, m, float(mc))
    if grid.gain(hi) < 1.0:
        return hi / config.dt_s
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if grid.gain(mid) < 1.0 else (lo, mid)
    return lo / config.dt_s
