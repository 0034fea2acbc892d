r"""Long-horizon norm-optimal ILC without N × N matrices: the stage-ordered LQ (KKT) system.

The update of :mod:`softarm.ilc.norm_optimal` is a finite-horizon LQ tracking problem (Amann,
Owens & Rogers, 1996). Writing the change :math:`\Delta = u^{j+1} - u^j` and the model states
:math:`x_{k+1} = A x_k + B \Delta_k`, :math:`x_0 = 0`, :math:`(P\Delta)_k = C x_{k+1}` (the
one-sample shift of :mod:`softarm.ilc.lifted`), the update minimises

.. math::

    \tfrac12 \sum_k w_{e,k} (e_k - C x_{k+1})^2 + \tfrac12 \Delta^T H \Delta + \Delta^T g,
    \qquad H = W_{\Delta u} + D^T W_{\dot u} D, \quad g = D^T W_{\dot u} D u^j .

Its optimality conditions, with multipliers :math:`\lambda_{k+1}` for the dynamics, are

.. math::

    (H \Delta)_k - B^T \lambda_{k+1} &= -g_k, \\
    C^T w_{e,k} C x_{k+1} + \lambda_{k+1} - A^T \lambda_{k+2} &= C^T w_{e,k} e_k,
        \quad \lambda_{N+1} = 0, \\
    x_{k+1} - A x_k - B \Delta_k &= 0 .

Ordered by stage, :math:`[\Delta_k, x_{k+1}, \lambda_{k+1}]_{k=0}^{N-1}`, this symmetric
indefinite system is banded (bandwidth O(n)). It is LU-factored once (SuperLU, natural order,
partial pivoting): a stage-by-stage elimination that plays the role of the Riccati recursion of
the LQ problem, in compiled code. Each update is one O(N n²) sparse solve. The time-varying
diagonal weights enter stage by stage; :math:`W_{\dot u}` (diagonal) makes :math:`H` tridiagonal,
which couples consecutive stages instead of augmenting the state. Eliminating :math:`x, \lambda`
gives exactly :math:`M \Delta = P^T W_e e - g`, the dense solution.

A matrix-free product with :math:`M` (Toeplitz products by FFT, O(N log N)) is provided to check
the residual and, optionally, to apply iterative refinement.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.sparse.linalg import splu

from softarm.ilc.lifted import DiscreteSISO, markov_parameters, toeplitz_matvec, toeplitz_rmatvec
from softarm.ilc.weights import ILCWeights

FloatArray = npt.NDArray[np.float64]


class StructuredNormOptimalILC:
    """Norm-optimal ILC for one axis via the banded LQ/KKT system; equals the dense solver.

    Parameters
    ----------
    sys : DiscreteSISO
        Nominal discrete model (strictly proper, ``D = 0``; lifted with the one-sample shift).
    weights : ILCWeights
        Weights for horizon N; each must be diagonal (scalar or time-varying vector).
    refine : int
        Steps of iterative refinement using the FFT product with :math:`M` (0 = plain solve).

    Notes
    -----
    Setup O(N n³) time and O(N n²) memory; update O(N n²) (+ O(N log N) per refinement step).
    """

    def __init__(self, sys: DiscreteSISO, weights: ILCWeights, refine: int = 0) -> None:
        for w in (weights.w_e, weights.w_du, weights.w_udot):
            if not w.is_diagonal:
                raise ValueError(
                    f"{w.name} is a full matrix; the structured solver needs diagonal "
                    "(scalar or time-varying) weights; use NormOptimalILC for full weights"
                )
        if sys.D != 0.0:
            raise ValueError(f"system {sys.label!r} has feedthrough D={sys.D}; need D = 0")
        if refine < 0:
            raise ValueError(f"refine must be >= 0, got {refine}")
        self._sys = sys
        self._weights = weights
        self._refine = int(refine)
        self._D = weights.difference()
        assert weights.w_udot.diag is not None and weights.w_du.diag is not None
        self._DtWD = (self._D.T @ sparse.diags(weights.w_udot.diag) @ self._D).tocsr()
        self._H = (sparse.diags(weights.w_du.diag) + self._DtWD).tocsr()
        self._h: FloatArray | None = None  # Markov parameters, computed on first FFT use
        self._lu = splu(self._kkt().tocsc(), permc_spec="NATURAL")

    @property
    def n(self) -> int:
        """Horizon (samples)."""
        return self._weights.n

    @property
    def weights(self) -> ILCWeights:
        """Weights used for the factorisation."""
        return self._weights

    @property
    def system(self) -> DiscreteSISO:
        """Nominal model."""
        return self._sys

    def with_weights(self, weights: ILCWeights) -> StructuredNormOptimalILC:
        """Refactored solver for the same model and new weights."""
        return StructuredNormOptimalILC(self._sys, weights, self._refine)

    @property
    def _stage(self) -> int:
        return 1 + 2 * self._sys.order

    def _kkt(self) -> sparse.coo_matrix:
        """Assemble the symmetric stage-ordered KKT matrix (see module docstring)."""
        n, nx, s = self.n, self._sys.order, self._stage
        A, B, C = self._sys.A, self._sys.B[:, 0], self._sys.C[0]
        assert self._weights.w_e.diag is not None
        we = self._weights.w_e.diag
        k = np.arange(n)
        d_idx = k * s  # Δ_k
        x_idx = d_idx[:, None] + 1 + np.arange(nx)  # x_{k+1}
        l_idx = x_idx + nx  # λ_{k+1}
        rows: list[npt.NDArray[np.intp]] = []
        cols: list[npt.NDArray[np.intp]] = []
        vals: list[FloatArray] = []

        def add(r: npt.ArrayLike, c: npt.ArrayLike, v: npt.ArrayLike, sym: bool) -> None:
            r_, c_, v_ = np.broadcast_arrays(np.asarray(r), np.asarray(c), np.asarray(v, float))
            rows.append(r_.ravel())
            cols.append(c_.ravel())
            vals.append(v_.ravel())
            if sym:
                rows.append(c_.ravel())
                cols.append(r_.ravel())
                vals.append(v_.ravel())

        Hc = self._H.tocoo()
        add(d_idx[Hc.row], d_idx[Hc.col], Hc.data, sym=False)  # H (already symmetric)
        add(d_idx[:, None], l_idx, -B[None, :], sym=True)  # -Bᵀ λ_{k+1}
        CtC = np.outer(C, C)
        add(x_idx[:, :, None], x_idx[:, None, :], we[:, None, None] * CtC, sym=False)
        add(x_idx, l_idx, 1.0, sym=True)  # I between x_{k+1} and λ_{k+1}
        # -Aᵀ λ_{k+2} in the row of x_{k+1}: entry (x_{k+1}[a], λ_{k+2}[b]) = -A[b, a]
        add(x_idx[:-1, :, None], l_idx[1:, None, :], -A.T[None, :, :], sym=True)
        size = n * s
        return sparse.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(size, size),
        )

    def _solve_kkt(self, rhs_d: FloatArray, rhs_x: FloatArray | None) -> FloatArray:
        n, nx, s = self.n, self._sys.order, self._stage
        k = rhs_d.shape[1:]  # () for one right-hand side, (m,) for m of them
        b = np.zeros((n, s, *k))
        b[:, 0] = rhs_d
        if rhs_x is not None:
            b[:, 1 : 1 + nx] = rhs_x
        sol = self._lu.solve(b.reshape(n * s, *k))
        return np.asarray(sol.reshape(n, s, *k)[:, 0], dtype=float)

    def solve(self, b: npt.ArrayLike) -> FloatArray:
        """:math:`M^{-1} b` for one vector (shape (N,)) or several columns (shape (N, m))."""
        b = np.asarray(b, dtype=float)
        if b.ndim not in (1, 2) or b.shape[0] != self.n:
            raise ValueError(f"b must have shape ({self.n},) or ({self.n}, m), got {b.shape}")
        x = self._solve_kkt(b, None)
        for _ in range(self._refine):
            r = b - (
                self.matvec(x) if b.ndim == 1 else np.column_stack([self.matvec(c) for c in x.T])
            )
            x = x + self._solve_kkt(r, None)
        return x

    def markov(self) -> FloatArray:
        """Markov parameters :math:`C A^i B`, i < N (first column of P)."""
        if self._h is None:
            self._h = markov_parameters(self._sys, self.n, shift=1)
        return self._h

    def matvec(self, v: npt.ArrayLike) -> FloatArray:
        r"""Matrix-free :math:`(P^T W_e P + W_{\Delta u} + D^T W_{\dot u} D) v`, O(N log N)."""
        v = np.asarray(v, dtype=float)
        h = self.markov()
        w = self._weights
        PtWePv = toeplitz_rmatvec(h, w.w_e.matvec(toeplitz_matvec(h, v)))
        return np.asarray(PtWePv + self._H @ v, dtype=float)

    def update(self, u: npt.ArrayLike, e: npt.ArrayLike) -> FloatArray:
        r""":math:`u^{j+1} = u^j + \Delta`, :math:`M\Delta = P^T W_e e^j - D^T W_{\dot u} D u^j`.

        One sparse solve: the error enters the state rows as :math:`C^T w_{e,k} e_k`.
        """
        u = np.asarray(u, dtype=float)
        e = np.asarray(e, dtype=float)
        if u.shape != (self.n,) or e.shape != (self.n,):
            raise ValueError(f"u and e must have shape ({self.n},), got {u.shape}, {e.shape}")
        assert self._weights.w_e.diag is not None
        g = self._DtWD @ u
        rhs_x = (self._weights.w_e.diag * e)[:, None] * self._sys.C[0][None, :]
        delta = self._solve_kkt(-g, rhs_x)
        if self._refine:
            b = toeplitz_rmatvec(self.markov(), self._weights.w_e.diag * e) - g
            for _ in range(self._refine):
                delta = delta + self._solve_kkt(b - self.matvec(delta), None)
        return np.asarray(u + delta, dtype=float)


def make_structured(
    sys: DiscreteSISO, weights: ILCWeights, refine: int = 0
) -> StructuredNormOptimalILC:
    """Convenience constructor mirroring :meth:`NormOptimalILC.from_system`."""
    return StructuredNormOptimalILC(sys, weights, refine)
