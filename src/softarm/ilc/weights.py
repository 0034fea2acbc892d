r"""Weights of the norm-optimal ILC cost and the derivative operator.

The cost of one update (paper eq. (16)), per axis over a horizon of ``n`` samples:

.. math::

    J(u^{j+1}) = \tfrac12 \left[ e^{j+1\,T} W_e e^{j+1}
        + (u^{j+1} - u^j)^T W_{\Delta u} (u^{j+1} - u^j)
        + u^{j+1\,T} D^T W_{\dot u} D u^{j+1} \right],

with :math:`W_e \succeq 0`, :math:`W_{\Delta u} \succ 0`, :math:`W_{\dot u} \succeq 0` and
:math:`D = \tilde D / T_s` the forward first difference (last row zero), so :math:`D u` is in
[rad/s] when ``u`` is in [rad] and ``T_s`` in [s].

Each weight may be given as a scalar (``w I``), a length-``n`` vector (time-varying diagonal) or a
full symmetric ``n × n`` matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy import sparse

FloatArray = npt.NDArray[np.float64]
WeightLike = float | npt.ArrayLike

_NAMES = {"w_e": "W_e", "w_du": "W_Δu", "w_udot": "W_u̇"}


class WeightError(ValueError):
    """A weight has the wrong shape, is not symmetric, or is not (semi)definite as required."""


@dataclass(frozen=True)
class Weight:
    """One validated weight matrix, kept diagonal when it was given diagonal.

    Attributes
    ----------
    name : str
        Name used in error messages (``W_e``, ``W_Δu``, ``W_u̇``).
    diag : ndarray or None
        Diagonal (length n) when the weight is diagonal.
    full : ndarray or None
        Full symmetric matrix (n × n) otherwise.
    """

    name: str
    diag: FloatArray | None
    full: FloatArray | None

    @property
    def n(self) -> int:
        """Horizon length."""
        return int(self.diag.size if self.diag is not None else self.full.shape[0])  # type: ignore[union-attr]

    @property
    def is_diagonal(self) -> bool:
        """True if stored as a diagonal."""
        return self.diag is not None

    def matrix(self) -> FloatArray:
        """Dense n × n matrix."""
        if self.diag is not None:
            return np.diag(self.diag)
        assert self.full is not None
        return self.full

    def matvec(self, x: FloatArray) -> FloatArray:
        """:math:`W x`."""
        if self.diag is not None:
            return self.diag * x
        assert self.full is not None
        return self.full @ x

    def scaled(self, factor: float) -> Weight:
        """Weight multiplied by ``factor`` (> 0)."""
        if not (np.isfinite(factor) and factor > 0):
            raise WeightError(f"scale factor for {self.name} must be > 0, got {factor}")
        if self.diag is not None:
            return Weight(self.name, self.diag * factor, None)
        assert self.full is not None
        return Weight(self.name, self.full * factor, None)


def make_weight(value: WeightLike, n: int, name: str, definiteness: Literal["psd", "pd"]) -> Weight:
    """Validate and store a weight for horizon ``n``.

    Parameters
    ----------
    value : float or array_like
        Scalar, length-``n`` diagonal or ``n × n`` symmetric matrix.
    n : int
        Horizon (samples per axis).
    name : str
        Name for messages.
    definiteness : {"psd", "pd"}
        Required: positive semidefinite or positive definite.

    Raises
    ------
    WeightError
        Naming the weight, for a wrong shape, non-finite entries, asymmetry or indefiniteness.
    """
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise WeightError(f"{name} contains non-finite entries")
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.ndim == 1:
        if arr.shape != (n,):
            raise WeightError(f"{name} as a diagonal must have length {n}, got {arr.shape[0]}")
        low = float(arr.min())
        if definiteness == "pd" and low <= 0:
            raise WeightError(f"{name} must be positive definite (all diagonal entries > 0)")
        if definiteness == "psd" and low < 0:
            raise WeightError(f"{name} must be positive semidefinite (diagonal entries >= 0)")
        return Weight(name, arr.copy(), None)
    if arr.ndim != 2 or arr.shape != (n, n):
        raise WeightError(
            f"{name} must be a scalar, a length-{n} vector or {n}×{n}; got {arr.shape}"
        )
    scale = max(float(np.abs(arr).max()), 1e-300)
    # Symmetry tolerance: a few ulps of the largest entry, enough for matrices assembled by
    # products such as Aᵀ A, which are symmetric only to rounding.
    if np.abs(arr - arr.T).max() > 64 * np.finfo(float).eps * scale:
        raise WeightError(f"{name} must be symmetric")
    sym = 0.5 * (arr + arr.T)
    lam_min = float(np.linalg.eigvalsh(sym)[0])
    # Eigenvalues of a symmetric matrix are computed to ~ n·eps·‖W‖; a semidefinite weight may
    # show a slightly negative smallest eigenvalue of that size.
    tol = n * np.finfo(float).eps * scale
    if definiteness == "pd" and lam_min <= tol:
        raise WeightError(f"{name} must be positive definite (smallest eigenvalue {lam_min:.3g})")
    if definiteness == "psd" and lam_min < -tol:
        raise WeightError(
            f"{name} must be positive semidefinite (smallest eigenvalue {lam_min:.3g})"
        )
    return Weight(name, None, sym)


def difference_operator(n: int, dt: float) -> sparse.csr_matrix:
    r""":math:`D = \tilde D / T_s`: rows ``(u_{k+1} - u_k)/T_s``, k < n-1; last row zero [1/s]."""
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive sample time [s], got {dt!r}")
    main = np.full(n, -1.0 / dt)
    main[-1] = 0.0
    upper = np.full(max(n - 1, 0), 1.0 / dt)
    return sparse.diags([main, upper], [0, 1], shape=(n, n), format="csr")


@dataclass(frozen=True)
class ILCWeights:
    """Weights of the cost, validated for a horizon ``n``.

    Use :meth:`create` to build from scalars, vectors or matrices.
    """

    w_e: Weight
    w_du: Weight
    w_udot: Weight
    dt: float

    @classmethod
    def create(
        cls, n: int, dt: float, w_e: WeightLike, w_du: WeightLike, w_udot: WeightLike = 0.0
    ) -> ILCWeights:
        r"""Validate the three weights for horizon ``n`` and sample time ``dt`` [s].

        Units: with ``e`` and ``u`` in rad, :math:`W_e`, :math:`W_{\Delta u}` are in 1/rad² and
        :math:`W_{\dot u}` in s²/rad² (it weighs rates in rad/s).
        """
        if n < 2:
            raise WeightError(f"horizon n must be >= 2 samples, got {n}")
        if not (np.isfinite(dt) and dt > 0):
            raise WeightError(f"dt must be a positive sample time [s], got {dt!r}")
        return cls(
            make_weight(w_e, n, "W_e", "psd"),
            make_weight(w_du, n, "W_Δu", "pd"),
            make_weight(w_udot, n, "W_u̇", "psd"),
            float(dt),
        )

    @property
    def n(self) -> int:
        """Horizon length."""
        return self.w_e.n

    @property
    def all_diagonal(self) -> bool:
        """True when every weight is diagonal (needed by the structured solver)."""
        return self.w_e.is_diagonal and self.w_du.is_diagonal and self.w_udot.is_diagonal

    def difference(self) -> sparse.csr_matrix:
        """The operator :math:`D` for this horizon."""
        return difference_operator(self.n, self.dt)

    def derivative_penalty(self) -> FloatArray:
        r"""Dense :math:`D^T W_{\dot u} D`."""
        D = self.difference()
        if self.w_udot.diag is not None:  # tridiagonal, O(n) before densifying
            return np.asarray((D.T @ sparse.diags(self.w_udot.diag) @ D).toarray(), dtype=float)
        WD = np.asarray(D.T @ self.w_udot.matrix()).T  # W D (W symmetric), O(n²) with sparse D
        return np.asarray(D.T @ WD, dtype=float)

    def with_du_scale(self, factor: float) -> ILCWeights:
        r"""Copy with :math:`W_{\Delta u}` multiplied by ``factor`` (slower, more averaging)."""
        return ILCWeights(self.w_e, self.w_du.scaled(factor), self.w_udot, self.dt)
