r"""Dense norm-optimal ILC update (paper Sec. V-B, eq. (16)-(19)), one axis.

With the nominal lifted model :math:`P` and the model prediction
:math:`e^{j+1} = e^j - P (u^{j+1} - u^j)`, the minimiser of the cost in
:mod:`softarm.ilc.weights` satisfies

.. math::

    M u^{j+1} = (P^T W_e P + W_{\Delta u}) u^j + P^T W_e e^j, \qquad
    M = P^T W_e P + W_{\Delta u} + D^T W_{\dot u} D,

i.e. :math:`u^{j+1} = Q u^j + L e^j` with :math:`Q = M^{-1}(P^T W_e P + W_{\Delta u})` and
:math:`L = M^{-1} P^T W_e`. :math:`M \succ 0` because :math:`W_{\Delta u} \succ 0`; it is factored
once by Cholesky and each update is one pair of triangular solves. The right-hand side is formed as
:math:`P^T W_e (P u^j + e^j) + W_{\Delta u} u^j`. Updates run once per trial (between trials), not
at the 50 Hz control rate.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
from scipy.linalg import cho_factor, cho_solve

from softarm.ilc.lifted import DiscreteSISO, lifted_matrix
from softarm.ilc.weights import ILCWeights, Weight

FloatArray = npt.NDArray[np.float64]


@runtime_checkable
class ILCSolver(Protocol):
    """What the learning driver needs from a per-axis solver."""

    @property
    def n(self) -> int:
        """Horizon (samples)."""
        ...

    @property
    def weights(self) -> ILCWeights:
        """The weights the solver was factored with."""
        ...

    def update(self, u: FloatArray, e: FloatArray) -> FloatArray:
        """Next correction :math:`u^{j+1}` from the correction and lifted error of trial j."""
        ...

    def with_weights(self, weights: ILCWeights) -> ILCSolver:
        """New solver for the same model and different weights (refactored)."""
        ...


def _vec(x: npt.ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _left_multiply(w: Weight, X: FloatArray) -> FloatArray:
    """:math:`W X` for a matrix ``X`` (row scaling when ``W`` is diagonal)."""
    if w.diag is not None:
        return np.asarray(w.diag[:, None] * X, dtype=float)
    return np.asarray(w.matrix() @ X, dtype=float)


class NormOptimalILC:
    """Dense closed-form norm-optimal ILC for one axis.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Nominal lifted model (see :func:`softarm.ilc.lifted.lifted_matrix`); any matrix is
        accepted, not only Toeplitz (e.g. a time-varying LPV lifting).
    weights : ILCWeights
        Validated weights for horizon n (any of scalar, diagonal, full).

    Notes
    -----
    Setup costs O(n³) (forming :math:`P^T W_e P` and the Cholesky factor); an update costs O(n²).
    """

    def __init__(self, P: npt.ArrayLike, weights: ILCWeights) -> None:
        P = np.asarray(P, dtype=float)
        n = weights.n
        if P.shape != (n, n):
            raise ValueError(f"P must be {n}×{n} to match the weights, got {P.shape}")
        self._P = P
        self._weights = weights
        # Only P and the factor of M are kept (2 n² floats; 1.6 GB at n = 10⁴).
        M = P.T @ _left_multiply(weights.w_e, P)  # Pᵀ W_e P
        M += weights.w_du.matrix()
        M += weights.derivative_penalty()
        self._chol = cho_factor(M, lower=True, overwrite_a=True, check_finite=False)

    @classmethod
    def from_system(cls, sys: DiscreteSISO, weights: ILCWeights, shift: int = 1) -> NormOptimalILC:
        """Build from a discrete SISO model by lifting it over ``weights.n`` samples."""
        return cls(lifted_matrix(sys, weights.n, shift), weights)

    @property
    def n(self) -> int:
        """Horizon (samples)."""
        return self._weights.n

    @property
    def P(self) -> FloatArray:
        """Nominal lifted model."""
        return self._P

    @property
    def weights(self) -> ILCWeights:
        """Weights used for the factorisation."""
        return self._weights

    def with_weights(self, weights: ILCWeights) -> NormOptimalILC:
        """Refactored solver for the same model and new weights."""
        return NormOptimalILC(self._P, weights)

    def solve(self, rhs: npt.ArrayLike) -> FloatArray:
        """:math:`M^{-1} b` (for one vector or column-stacked vectors) with the stored factor."""
        b = np.asarray(rhs, dtype=float)
        return np.asarray(cho_solve(self._chol, b, check_finite=False), dtype=float)

    def rhs(self, u: npt.ArrayLike, e: npt.ArrayLike) -> FloatArray:
        r""":math:`(P^T W_e P + W_{\Delta u}) u + P^T W_e e`."""
        u = _vec(u, self.n, "u")
        e = _vec(e, self.n, "e")
        w = self._weights
        return np.asarray(self._P.T @ w.w_e.matvec(self._P @ u + e) + w.w_du.matvec(u), dtype=float)

    def update(self, u: npt.ArrayLike, e: npt.ArrayLike) -> FloatArray:
        """:math:`u^{j+1} = Q u^j + L e^j`, evaluated as one Cholesky solve."""
        return self.solve(self.rhs(u, e))

    def learning_matrices(self) -> tuple[FloatArray, FloatArray]:
        """:math:`(Q, L)` computed by solves with the factor (no explicit inverse), O(n³)."""
        w = self._weights
        # M⁻¹(Pᵀ W_e P + W_Δu) = M⁻¹(M − Dᵀ W_u̇ D) = I − M⁻¹ Dᵀ W_u̇ D.
        Q = np.eye(self.n) - self.solve(w.derivative_penalty())
        L = self.solve(_left_multiply(w.w_e, self._P).T)  # M⁻¹ Pᵀ W_e (W_e symmetric)
        return Q, L

    def cost(self, u_next: npt.ArrayLike, u: npt.ArrayLike, e: npt.ArrayLike) -> float:
        """Cost :math:`J(u^{j+1})` with the model-predicted error :math:`e - P(u^{j+1} - u)`."""
        u_next = _vec(u_next, self.n, "u_next")
        u = _vec(u, self.n, "u")
        e = _vec(e, self.n, "e")
        w = self._weights
        e_next = e - self._P @ (u_next - u)
        du = u_next - u
        Du = w.difference() @ u_next
        return 0.5 * float(
            e_next @ w.w_e.matvec(e_next) + du @ w.w_du.matvec(du) + Du @ w.w_udot.matvec(Du)
        )
