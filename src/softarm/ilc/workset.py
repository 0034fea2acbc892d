r"""Working-set dual method for constrained norm-optimal ILC, on top of the structured closed form.

The problem of :mod:`softarm.ilc.constrained`, written in the correction change
:math:`\Delta = [\Delta_\alpha, \Delta_\beta]` [rad], is

.. math::

    \min_\Delta \tfrac12 \Delta^T M \Delta - b^T \Delta
    \quad \text{s.t.} \quad A \Delta \le c,
    \qquad M = \mathrm{blkdiag}_a(P_a^T W_e P_a + H_a),
    \quad b_a = P_a^T W_e e_a - D^T W_{\dot u} D u_a ,

with every limit of :func:`~softarm.ilc.constrained_rows.constraint_rows` as one-sided rows
(a two-sided row gives :math:`+r \le hi` and :math:`-r \le -lo`); a row of the actuation reads
:math:`a_i^T \Delta = r_i^T \hat G \Delta`, :math:`\hat G = \mathrm{blkdiag}(G_\alpha, G_\beta)`.
:math:`M` is never formed: :math:`M^{-1} x` is one solve of the factored banded KKT system of
:class:`~softarm.ilc.structured.StructuredNormOptimalILC` per axis (O(N n²)), and
:math:`A \Delta`, :math:`A^T \mu` are FFT Toeplitz products (O(N log N)) plus sparse rows.

Dual on a working set
---------------------
For a working set :math:`W` of rows, the minimiser subject to :math:`A_W \Delta \le c_W` is
:math:`\Delta(\lambda) = \Delta_0 - M^{-1} A_W^T \lambda`, :math:`\Delta_0 = M^{-1} b` (the
closed form), with :math:`\lambda \ge 0` minimising the dual

.. math::

    \varphi(\lambda) = \tfrac12 \lambda^T K \lambda - \lambda^T (A_W \Delta_0 - c_W),
    \qquad K = A_W M^{-1} A_W^T, \qquad
    \nabla \varphi(\lambda) = s(\lambda) = c_W - A_W \Delta(\lambda)

(the slack). Here :math:`|W|` is large (about 0.44 rows per sample on the benchmark: 4·10³ at
N = 10⁴), so neither :math:`M^{-1} A_W^T` (|W| solves) nor a dense :math:`K` is affordable.
:math:`M^{-1}` decays away from the diagonal (about a decade per 10 samples on the default
model), so :math:`K_{ij}` is negligible for rows far apart in time. The method therefore uses

* an approximate :math:`\tilde K`: the entries with :math:`|t_i - t_j| \le L` (``reach``,
  :math:`t_i` the latest sample of row i), found by *probing*: rows sorted by time are coloured
  :math:`i \bmod C` with :math:`C` the largest number of rows in any :math:`2L+1` samples, so
  that rows of one colour lie more than :math:`2L+1` samples apart; one solve
  :math:`Y_c = M^{-1} A_W^T 1_c` per colour gives :math:`\tilde K_{ji} = (A_W Y_c)_j` for the
  one row i of colour c within L of j, then symmetrised. L is where the Markov parameters of
  :math:`G` fell below 5 % of their peak (:func:`default_reach`; it sets the speed only);
* the *exact* gradient :math:`s(\lambda)`, from one exact :math:`\Delta(\lambda)` per step.

Each step solves the bound-constrained model

.. math::

    \lambda^+ = \arg\min_{\mu \ge 0}\ \tfrac12 (\mu - \lambda)^T
        (\tilde K + \rho\, \mathrm{diag}\tilde K) (\mu - \lambda) + s(\lambda)^T (\mu - \lambda)

(a primal-dual active-set / semismooth Newton method on the sparse matrix, PIQP as fallback),
then recomputes :math:`\Delta(\lambda^+)` exactly. The step is accepted only if the exact
dual decreases, :math:`\varphi(\lambda^+) \le \varphi(\lambda)` (computed from the row
values, no extra solve); otherwise the proximal weight ρ is raised 100× and the step redone
(it falls back 10× per accepted step, down to 1e-9). The proximal term vanishes at the fixed
point; it keeps the model convex where truncation made :math:`\tilde K` indefinite and bounds
the steps along dependent rows (many rate rows share the four actuation values of two samples,
so :math:`K` is singular). With :math:`\tilde K = K`, ρ → 0 this is the exact solution of the
working-set QP; otherwise a projected quasi-Newton step that converges linearly.

Working set and termination
---------------------------
Start: :math:`W` = rows violated by :math:`\Delta_0` by more than ``tol`` (the most violated
one per sample, ``per_sample``); after every step the rows violated by :math:`\Delta(\lambda)`
are added the same way (with :math:`\lambda_i = 0`, so φ is unchanged; only the new rows are
probed). The method stops when, at the exact :math:`\Delta(\lambda)`,

* no row of the full problem is violated by more than ``tol`` (primal feasibility),
* :math:`\max_{i \in W} |\min(\lambda_i \tilde K_{ii}, s_i)| \le` ``tol`` (the natural residual
  of :math:`\lambda \ge 0,\ s \ge 0,\ \lambda_i s_i = 0`, in the units of the rows),

and :math:`\lambda = 0` outside :math:`W`. Stationarity
:math:`M \Delta - b + A^T \lambda = 0` holds by construction (up to the KKT solve's rounding),
so at exit the KKT conditions of the *full* QP hold to ``tol``: for a convex QP this is its
(unique, M ≻ 0) minimiser. No step or iteration count is assumed: the outer loop is capped at
``max_iter`` and fails with :class:`~softarm.ilc.constrained.ConstrainedSolveError`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.sparse.linalg import splu

from softarm.ilc.constrained_rows import ConstrainedSolveError, ConstraintRows


class ClosedForm(Protocol):
    """What the method needs of a factored closed form: the horizon and :math:`M^{-1} x`
    (:class:`~softarm.ilc.structured.StructuredNormOptimalILC`, or the dense
    :class:`~softarm.ilc.norm_optimal.NormOptimalILC` of a corrected model)."""

    @property
    def n(self) -> int: ...

    def solve(self, b: Any) -> Any: ...


FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
#: Smallest relative proximal diagonal ρ of the model (raised when a step is rejected).
_RHO_MIN = 1e-9


def default_reach(h_u: Mapping[str, FloatArray], rel: float = 0.05) -> int:
    """Probing reach L [samples]: where every actuation Markov parameter has decayed below
    ``rel`` of its peak (affects speed only; the result is exact either way)."""
    out = 1
    for h in h_u.values():
        a = np.abs(np.asarray(h, dtype=float))
        tail = np.maximum.accumulate(a[::-1])[::-1]
        below = np.flatnonzero(tail <= rel * a.max())
        out = max(out, int(below[0]) if below.size else a.size)
    return out


class _Ops:
    """Matrix-free products of one problem: Ĝ (FFT), M⁻¹ (structured KKT), the rows."""

    def __init__(
        self,
        rows: ConstraintRows,
        h_u: Mapping[str, FloatArray],
        closed: Mapping[str, ClosedForm],
    ) -> None:
        self.rows, self.axes = rows, rows.axes
        self.n = closed[self.axes[0]].n
        self.m_fft = 1 << int(np.ceil(np.log2(2 * self.n - 1)))
        self.hf = [np.fft.rfft(h_u[a], self.m_fft)[:, None] for a in self.axes]
        self.closed = [closed[a] for a in self.axes]
        self.solves = 0

    def _blocks(self, x: FloatArray) -> list[FloatArray]:
        return [x[i * self.n : (i + 1) * self.n] for i in range(len(self.axes))]

    def g(self, x: FloatArray) -> FloatArray:
        """:math:`\\hat G x`, x of shape (n_ax N, k)."""
        f = np.fft.rfft(x.reshape(len(self.axes), self.n, -1), self.m_fft, axis=1)
        y = np.fft.irfft(np.stack(self.hf) * f, self.m_fft, axis=1)[:, : self.n]
        return np.asarray(y.reshape(x.shape), dtype=float)

    def gt(self, x: FloatArray) -> FloatArray:
        """:math:`\\hat G^T x` (time reversal of :meth:`g`)."""
        r = x.reshape(len(self.axes), self.n, -1)[:, ::-1]
        return np.asarray(
            self.g(r.reshape(x.shape)).reshape(r.shape)[:, ::-1].reshape(x.shape), dtype=float
        )

    def minv(self, x: FloatArray) -> FloatArray:
        """:math:`M^{-1} x` per axis (one multi-column KKT solve each)."""
        self.solves += x.shape[1]
        return np.vstack([s.solve(b) for s, b in zip(self.closed, self._blocks(x), strict=True)])

    def value(self, x: FloatArray, R_p: sparse.csr_matrix, R_d: sparse.csr_matrix) -> FloatArray:
        """Row values :math:`R_p \\hat G x + R_d x`."""
        return np.asarray(R_p @ self.g(x) + R_d @ x, dtype=float)

    def adjoint(self, mu: FloatArray, R_p: sparse.csr_matrix, R_d: sparse.csr_matrix) -> FloatArray:
        """:math:`\\hat G^T R_p^T \\mu + R_d^T \\mu`."""
        return np.asarray(self.gt(np.asarray(R_p.T @ mu)) + R_d.T @ mu, dtype=float)


def _inner(K: sparse.csc_matrix, s: FloatArray, lam: FloatArray) -> tuple[FloatArray, int]:
    r"""argmin over :math:`\mu \ge 0` of :math:`\tfrac12 \mu^T K \mu + q^T \mu`,
    :math:`q = s - K\lambda` (primal-dual active set, warm-started at :math:`\lambda`)."""
    q = s - K @ lam
    c = 1.0 / K.diagonal()
    x, grad = lam.copy(), s.copy()
    free_prev: npt.NDArray[np.bool_] | None = None
    for it in range(1, 31):
        free = (x - c * grad) > 0
        if free_prev is not None and np.array_equal(free, free_prev):
            return np.maximum(x, 0.0), it
        x = np.zeros_like(s)
        idx = np.flatnonzero(free)
        if idx.size:
            x[idx] = splu(K[idx][:, idx].tocsc()).solve(-q[idx])
        grad = K @ x + q
        free_prev = free
    return _inner_piqp(K, q), 31


def _inner_piqp(K: sparse.csc_matrix, q: FloatArray) -> FloatArray:
    import piqp

    sol = piqp.SparseSolver()
    sol.settings.verbose = False
    sol.settings.eps_abs = sol.settings.eps_rel = 1e-11
    sol.settings.max_iter = 1000
    sol.setup(sparse.triu(K, format="csc"), q, x_l=np.zeros(q.size), x_u=np.full(q.size, np.inf))
    status = str(sol.solve()).split(".")[-1]
    if status != "PIQP_SOLVED":
        raise ConstrainedSolveError(f"working-set model QP: piqp {status}")
    return np.maximum(np.asarray(sol.result.x, dtype=float), 0.0)


class _Workset:
    """Rows in W (index into the full rows, side ±1), multipliers and the probed K̃ entries."""

    def __init__(self, ops: _Ops, reach: int) -> None:
        self.ops, self.reach = ops, reach
        self.t_all = ops.rows.sample()
        self.idx = np.zeros(0, dtype=np.intp)
        self.sign = np.zeros(0)
        self.lam = np.zeros(0)
        self.entries: list[tuple[IntArray, IntArray, FloatArray]] = []
        self.colors = 0
        self._k: sparse.csc_matrix | None = None

    def matrices(self) -> tuple[sparse.csr_matrix, sparse.csr_matrix]:
        """:math:`A_W` split as (R_p, R_d) with the side signs applied."""
        sg = sparse.diags(self.sign)
        return (
            (sg @ self.ops.rows.R_p[self.idx]).tocsr(),
            (sg @ self.ops.rows.R_d[self.idx]).tocsr(),
        )

    def add(self, idx: IntArray, sign: FloatArray) -> None:
        """Append rows (λ = 0) and probe their K̃ columns."""
        start = self.idx.size
        self.idx = np.concatenate([self.idx, idx])
        self.sign = np.concatenate([self.sign, sign])
        self.lam = np.concatenate([self.lam, np.zeros(idx.size)])
        self.R_p, self.R_d = self.matrices()
        self._probe(np.arange(start, self.idx.size))

    def widen(self, n: int) -> None:
        """Double the reach (at most the horizon n) and probe all of W again."""
        self.reach = min(2 * self.reach, n)
        self.entries, self._k = [], None
        self._probe(np.arange(self.idx.size))

    def _probe(self, new: IntArray) -> None:
        t_w = self.t_all[self.idx]
        order = new[np.argsort(t_w[new], kind="stable")]
        ts = t_w[order]
        sep = 2 * self.reach + 1
        n_col = int(np.max(np.searchsorted(ts, ts + sep, "right") - np.arange(ts.size)))
        color = np.arange(ts.size) % n_col
        E = np.zeros((self.idx.size, n_col))
        E[order, color] = 1.0
        Y = self.ops.minv(self.ops.adjoint(E, self.R_p, self.R_d))
        V = self.ops.value(Y, self.R_p, self.R_d)  # (|W|, colours)
        j = np.arange(self.idx.size)
        for c in range(n_col):
            pc, tc = order[c::n_col], ts[c::n_col]
            k = np.clip(np.searchsorted(tc, t_w), 1, max(tc.size - 1, 1))
            lo = np.clip(k - 1, 0, tc.size - 1)
            hi = np.clip(k, 0, tc.size - 1)
            near = np.where(np.abs(tc[lo] - t_w) <= np.abs(tc[hi] - t_w), lo, hi)
            ok = np.abs(tc[near] - t_w) <= self.reach
            self.entries.append((j[ok], pc[near[ok]], V[ok, c]))
        self.colors += n_col

    def k_tilde(self) -> sparse.csc_matrix:
        """Symmetrised probed :math:`\\tilde K` (cached while W is unchanged)."""
        w = self.idx.size
        if self._k is None or self._k.shape[0] != w:
            r, c, v = (np.concatenate(x) for x in zip(*self.entries, strict=True))
            S = sparse.csr_matrix((v, (r, c)), shape=(w, w))
            one = sparse.csr_matrix((np.ones(v.size), (r, c)), shape=(w, w))
            self._k = (S + S.T).multiply((one + one.T).power(-1.0)).tocsc()
        return self._k


def solve_workset(
    rows: ConstraintRows,
    h_u: Mapping[str, FloatArray],
    closed: Mapping[str, ClosedForm],
    delta0: Mapping[str, FloatArray],
    tol: float = 1e-8,
    reach: int | None = None,
    max_iter: int = 50,
    per_sample: int = 1,
) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    """The constrained minimiser Δ per axis [rad] by the working-set dual method (module doc).

    Parameters
    ----------
    rows : ConstraintRows
        All limit rows (the same as the sparse QP's).
    h_u : mapping axis -> ndarray
        First column of each :math:`G_a` (actuation Markov parameters) [bar/rad].
    closed : mapping axis -> ClosedForm
        The factored closed form of each axis for the current weights (gives :math:`M^{-1}`).
    delta0 : mapping axis -> ndarray
        The unconstrained change :math:`\\Delta_0 = M^{-1} b` [rad].
    tol : float
        Feasibility and complementarity tolerance [bar, or rad for the clamp rows].
    reach : int, optional
        Probing reach L [samples]; default :func:`default_reach`.
    max_iter : int
        Cap on outer steps (accepted and rejected).
    per_sample : int
        Violated rows added per sample and step (the most violated first).

    Returns
    -------
    delta : dict axis -> ndarray
        The constrained minimiser [rad].
    info : dict
        Steps, working-set size, rows with λ > 0, colours, solves, final residuals.
    """
    ops = _Ops(rows, h_u, closed)
    ws = _Workset(ops, default_reach(h_u) if reach is None else int(reach))
    d0 = np.concatenate([np.asarray(delta0[a], dtype=float) for a in rows.axes])[:, None]
    d, rho, rejected, slow, last, widened = d0, _RHO_MIN, 0, 0, np.inf, 0
    v = v0 = ops.value(d0, rows.R_p, rows.R_d)[:, 0]
    for it in range(max_iter + 1):
        excess = np.stack([v - rows.hi, rows.lo - v])  # (2, m): +side, −side
        if ws.idx.size:
            excess[(1 - ws.sign.astype(int)) // 2, ws.idx] = -np.inf  # already in W
        side, new = _worst_per_sample(excess, tol, ws.t_all, per_sample)
        if new.size:
            ws.add(new.astype(np.intp), (1.0 - 2.0 * side).astype(float))
        if ws.idx.size == 0:
            return _split(d0[:, 0], rows), {"iterations": it, "working_set": 0, "solves": 0}
        c_w = np.where(ws.sign > 0, rows.hi[ws.idx], -rows.lo[ws.idx])
        s = c_w - ws.sign * v[ws.idx]
        T = ws.k_tilde()
        natural = float(np.max(np.abs(np.minimum(ws.lam * T.diagonal(), s))))
        viol = float(max(np.max(v - rows.hi), np.max(rows.lo - v)))
        res = max(viol, natural)
        slow, last = (slow + 1 if res > 0.5 * last else 0), res
        if slow >= 2 and ws.reach < ops.n:  # K̃ too coarse for this model: widen the reach
            ws.widen(ops.n)
            T, slow, widened = ws.k_tilde(), 0, widened + 1
        if new.size == 0 and viol <= tol and natural <= tol:
            info = {
                "iterations": it,
                "rejected_steps": rejected,
                "working_set": int(ws.idx.size),
                "active_rows": int(np.count_nonzero(ws.lam > 0)),
                "active_samples": sorted({int(t) for t in ws.t_all[ws.idx[ws.lam > 0]]}),
                "colors": ws.colors,
                "reach_samples": ws.reach,
                "widened": widened,
                "solves": ops.solves,
                "max_violation": viol,
                "natural_residual": natural,
            }
            return _split(d[:, 0], rows), info
        if it == max_iter:
            break
        phi = _dual(ws, v0, v, c_w)
        lam, rho = _model_step(T, s, ws.lam, rho)
        d_new = d0 - ops.minv(ops.adjoint(lam[:, None], ws.R_p, ws.R_d))
        v_new = ops.value(d_new, rows.R_p, rows.R_d)[:, 0]
        lam_old, ws.lam = ws.lam, lam
        if _dual(ws, v0, v_new, c_w) > phi + 1e-12 * max(1.0, abs(phi)):
            ws.lam, rho, rejected = lam_old, rho * 100.0, rejected + 1  # model too poor
            continue
        d, v, rho = d_new, v_new, max(rho / 10.0, _RHO_MIN)
    raise ConstrainedSolveError(
        f"working set: no convergence in {max_iter} steps (violation {viol:.2e}, "
        f"natural residual {natural:.2e}, |W| = {ws.idx.size}; infeasible limits make the "
        "multipliers grow without bound)"
    )


def _dual(ws: _Workset, v0: FloatArray, v: FloatArray, c_w: FloatArray) -> float:
    r""":math:`\varphi(\lambda) = -\tfrac12 \lambda^T A_W(\Delta_0 + \Delta(\lambda))
    + \lambda^T c_W` from the exact row values at :math:`\Delta_0` and :math:`\Delta(\lambda)`."""
    a = ws.sign * (v0[ws.idx] + v[ws.idx])
    return float(-0.5 * ws.lam @ a + ws.lam @ c_w)


def _model_step(
    T: sparse.csc_matrix, s: FloatArray, lam: FloatArray, rho: float
) -> tuple[FloatArray, float]:
    """Minimiser of the model with proximal diagonal ρ·diag(K̃), ρ raised until it solves."""
    diag = sparse.diags(T.diagonal())
    while True:
        try:
            return _inner((T + rho * diag).tocsc(), s, lam)[0], rho
        except (ConstrainedSolveError, RuntimeError):
            if rho >= 1.0:
                raise
            rho *= 100.0


def _worst_per_sample(
    excess: FloatArray, tol: float, t: IntArray, k: int
) -> tuple[IntArray, IntArray]:
    """(side, row) of the violated rows, at most ``k`` per sample: the most violated."""
    side, row = np.nonzero(excess > tol)
    order = np.lexsort((-excess[side, row], t[row]))
    side, row = side[order], row[order]
    ts = t[row]
    first = np.searchsorted(ts, ts, "left")
    keep = (np.arange(ts.size) - first) < k
    return side[keep], row[keep]


def _split(x: FloatArray, rows: ConstraintRows) -> dict[str, FloatArray]:
    n = x.size // len(rows.axes)
    return {a: x[i * n : (i + 1) * n].copy() for i, a in enumerate(rows.axes)}
