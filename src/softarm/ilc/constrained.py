r"""Constrained norm-optimal ILC: the closed-form cost subject to the actuation limits, as a QP.

The update of :mod:`softarm.ilc.norm_optimal` minimises, per axis a,

.. math::

    J_a(\Delta_a) = \tfrac12 \big[ \|e^j_a - P_a \Delta_a\|^2_{W_e}
        + \|\Delta_a\|^2_{W_{\Delta u}} + \|D (u^j_a + \Delta_a)\|^2_{W_{\dot u}} \big],
    \qquad \Delta_a = u^{j+1}_a - u^j_a .

Here the same cost, summed over the axes, is minimised subject to the limits of the actuation.

How the pressure limits reach the correction
--------------------------------------------
The correction enters the *reference* of the feedback loop, so the controller output moves with
it through the lifted closed-loop map :math:`G_a` from the reference to :math:`\Delta p_a` [bar]
(the control sensitivity of the realised loop of :mod:`softarm.control.closed_loop`: same states
:math:`z` and matrices :math:`A, B` as the map to the angle, output
:math:`\Delta p = C_u z + D_u r` with :math:`C_u = [-D_c C_p,\ C_c]`, :math:`D_u = D_c`).
:math:`G_a` is lower-triangular Toeplitz with :math:`D_u` on its diagonal (the controller has
feedthrough, so input sample k acts on output sample k). As for the error, the next trial's
actuation is predicted from the measured one,

.. math::

    \Delta p^{j+1}_{a} = \Delta p^j_{a} + G_a \Delta_a ,

where :math:`\Delta p^j_a` is what the controller commanded in trial j (samples
:math:`0..N-1`; gravity feedforward and integrator included, so only the increment is modelled).

By the Delta Representation (:mod:`softarm.allocation`) the lowest bellows sits at
:math:`\bar p` and the highest at :math:`\bar p + \max_{XY} |p_X - p_Y|`; the three pairwise
differences are :math:`S [\Delta p_\alpha, \Delta p_\beta]^T` with

.. math::

    S = \begin{bmatrix} -1/\sqrt3 & -1 \\ 2/\sqrt3 & 0 \\ -1/\sqrt3 & 1 \end{bmatrix}
    \quad (\text{rows } AB,\ BC,\ CA).

The constraints at every sample k are therefore *linear* in the correction:

* bellows pressures :math:`p_X \le p_{max}`:
  :math:`\|S \Delta p_k\|_\infty \le p_{max} - \bar p_k - \text{margin}` (exact: the hexagon of
  admissible :math:`(\Delta p_\alpha, \Delta p_\beta)`); :math:`p_X \ge 0` holds by construction
  (:math:`p_X \ge \bar p \ge 0`);
* the controller's own limit :math:`|\Delta p_{a,k}| \le \Delta p_{max}` (per axis);
* the valve flow (rate) limits, filling :math:`p_{X,k+1} - p_{X,k} \le \dot p_{fill} T_s` and
  venting :math:`p_{X,k} - p_{X,k+1} \le \dot p_{vent} T_s`. Each bellows is
  :math:`p_X = \bar p + f_X(\Delta p)`, :math:`f_X = \max_i l_{X,i}^T \Delta p` over its three
  pieces :math:`\{0,\ p_X - p_Y,\ p_X - p_Z\}`: convex, so a rate limit on it is not convex.
  For any piece :math:`\pi` one has :math:`l_{X,\pi}^T \Delta p \le f_X(\Delta p)`, hence

  .. math::

      l_{X,i}^T \Delta p_{k+1} - l_{X,\pi_k}^T \Delta p_k
          \le \dot p_{fill} T_s - (\bar p_{k+1} - \bar p_k) \quad \forall i

  is a *sufficient*, linear condition for the filling limit (and symmetrically for venting). The
  pieces :math:`\pi_k` are those active in trial j's actuation, so the condition is tight
  wherever the next trial keeps the same lowest bellows, and safe everywhere else (a sequential
  convex inner approximation: the feasible set only shrinks, never grows);
* the correction clamp :math:`|u^j_a + \Delta_a| \le u_{max}` (the driver's bound, so the
  clamp after the update never cuts the optimum).

The pressure and rate limits couple α and β, so the QP is solved for both axes at once.

Hand-over of the lowest bellows (``relinearise``)
-------------------------------------------------
The piece :math:`\pi` that bounds the other sample may be *any* piece (each one bounds
:math:`f_X` from below), so the rows stay sufficient whichever is chosen; they are exact where
:math:`\pi` is the piece active in the solution itself. Trial j's pieces are wrong exactly where
the next trial moves the hand-over of the lowest bellows (the 60° return: B vents to p̄ while C
waits at p̄, then C fills). With ``relinearise = R`` the update is solved again with the pieces
of its own predicted actuation :math:`\Delta p^j + G\Delta^{(r)}`, up to R times, until no
piece changes (a sequential convex programme). Each pass keeps the previous solution feasible
(at :math:`\Delta^{(r)}` the new rows *are* the exact rate limits, which it satisfies), so the
cost never increases from pass to pass, and the last rows model the hand-over where the
update puts it. Levels and bounds stay those of trial j's actuation.

The QP
------
No :math:`N \times N` matrix is formed: with the model states :math:`x_{a,k+1} = A_a x_{a,k} +
B_a \Delta_{a,k}`, :math:`x_{a,0} = 0`, the predicted output change is :math:`C_a x_{a,k+1}` and
the actuation change :math:`C_{u,a} x_{a,k} + D_{u,a} \Delta_{a,k}`. Variables
:math:`[\Delta_{a,k}, x_{a,k+1}]` ordered by stage (then axis), the cost is
:math:`\tfrac12 \sum_k w_{e,k}(e_k - C x_{k+1})^2 + \tfrac12 \Delta^T H \Delta + g^T \Delta`
with :math:`H = W_{\Delta u} + D^T W_{\dot u} D` (tridiagonal), :math:`g = D^T W_{\dot u} D u^j`,
the dynamics are equality constraints, and every limit is a two-sided row: a banded sparse QP of
:math:`N (2 + n_x)` variables per axis (the actuation change :math:`\delta p_{a,k}` is a
variable of its own, tied by an equality, so each limit row has a few entries), diagonal
weights only (like the structured solver). It is
solved by PIQP (interior point: fastest of the three QP solvers in
``benchmarks/ilc_constrained.py``, 2–5× faster than Clarabel and 10× faster than OSQP at
N = 10⁴, same solution), Clarabel or OSQP.

The working-set dual method (``solver="workset"``, the default; :mod:`softarm.ilc.workset`)
assembles no QP: it starts from the closed form :math:`\Delta_0 = M^{-1} b` of the factored
structured solver, evaluates every limit row matrix-free (FFT Toeplitz products), and adds the
violated rows to a working set whose dual it solves, until the KKT conditions of the *full*
problem hold to ``tol``. Both solvers use the same rows
(:func:`~softarm.ilc.constrained_rows.constraint_rows`). By measurement (CPU time, same
benchmark) it is faster than PIQP at every benchmarked horizon: 0.65 s against 3.2 s at N = 10⁴.

Fast path
---------
The unconstrained minimiser (the closed form, any :class:`~softarm.ilc.ILCSolver`) is
checked against the predicted limits first; when it satisfies all of them it *is* the
constrained minimiser (a convex problem whose unconstrained minimiser is feasible), and it is
returned unchanged without a QP.

What the certificate still guarantees
-------------------------------------
For a quadratic cost :math:`\tfrac12 \|u - \hat u\|_M^2 + c` (:math:`M` of the closed form,
:math:`\hat u = Q u^j + L e^j` the unconstrained update), the constrained minimiser over a closed
convex set :math:`\mathcal U` is the :math:`M`-norm projection,
:math:`u^{j+1} = \Pi^M_{\mathcal U}(Q u^j + L e^j)`, and projections onto convex sets are
non-expansive in their norm. Hence, for a feasible set that is the same in every trial (the
nominal actuation model :math:`\Delta p = G u + \Delta p_0`) and a true plant :math:`P_t`:

* if :math:`\sigma_M = \|M^{1/2} (Q - L P_t) M^{-1/2}\|_2 < 1`, the constrained iteration is a
  contraction in the :math:`M`-norm: a unique fixed point :math:`u^*_{\mathcal U}` exists and
  :math:`\|u^{j+1} - u^*_{\mathcal U}\|_M \le \sigma_M \|u^j - u^*_{\mathcal U}\|_M` (monotone
  convergence) — :func:`projected_certificate`;
* with an exact model (:math:`P_t = P`) the update is a proximal-point step of
  :math:`f(u) = \tfrac12\|e(u)\|^2_{W_e} + \tfrac12\|Du\|^2_{W_{\dot u}}` restricted to
  :math:`\mathcal U` in the :math:`W_{\Delta u}` metric: :math:`f(u^{j+1}) \le f(u^j)` every
  trial (with :math:`W_{\dot u} = 0`: the weighted error norm never grows) and the iteration
  converges to the best feasible correction.

What it does not guarantee: the spectral-radius-only case (:math:`\rho < 1 \le \sigma_M`), where
a projection can break convergence; and limits that hold for the true actuation when the
actuation model :math:`G` is wrong — the prediction error of :math:`G_a \Delta_a` is not
bounded here, so the margin (``margin_bar``) and the re-measured :math:`\Delta p^j` of every
trial absorb it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import sparse

from softarm.ilc.constrained_rows import (
    PAIR_AXES,
    PAIRWISE,
    PIECES,
    ActuationLimits,
    ConstrainedSolveError,
    ConstraintRows,
    active_pieces,
    bellows_above_pbar,
    constraint_rows,
)
from softarm.ilc.lifted import DiscreteSISO, toeplitz_matvec
from softarm.ilc.structured import StructuredNormOptimalILC
from softarm.ilc.weights import ILCWeights
from softarm.ilc.workset import solve_workset

FloatArray = npt.NDArray[np.float64]
SOLVERS = ("piqp", "clarabel", "osqp", "workset")
__all__ = [
    "PAIRWISE",
    "PAIR_AXES",
    "PIECES",
    "SOLVERS",
    "ActuationLimits",
    "ConstrainedNormOptimalILC",
    "ConstrainedSolveError",
    "ConstrainedStep",
    "ConstraintRows",
    "LoopModel",
    "bellows_above_pbar",
    "projected_certificate",
]


@dataclass(frozen=True)
class LoopModel:
    r"""Nominal closed loop of one axis with two outputs: angle and controller output.

    :math:`z_{k+1} = A z_k + B r_k`, :math:`y_k = C z_k` [rad],
    :math:`\Delta p_k = C_u z_k + D_u r_k` [bar]; ``r`` the reference [rad].

    Attributes
    ----------
    angle : DiscreteSISO
        The map r → y (strictly proper; the lifted P of the learning).
    C_u : ndarray, shape (1, n)
        Output matrix of the controller output [bar per state unit].
    D_u : float
        Feedthrough r → Δp [bar/rad].
    """

    angle: DiscreteSISO
    C_u: FloatArray
    D_u: float

    def __post_init__(self) -> None:
        C_u = np.asarray(self.C_u, dtype=float).reshape(1, -1)
        if C_u.shape[1] != self.angle.order:
            raise ValueError(f"C_u must have {self.angle.order} columns, got {C_u.shape[1]}")
        if self.angle.D != 0.0:
            raise ValueError("the angle map must be strictly proper (D = 0)")
        object.__setattr__(self, "C_u", C_u)
        object.__setattr__(self, "D_u", float(self.D_u))

    @property
    def order(self) -> int:
        """State dimension."""
        return self.angle.order

    def actuation_markov(self, n: int) -> FloatArray:
        """First column of :math:`G`: :math:`D_u, C_u B, C_u A B, \\dots` (length n)."""
        h = np.empty(n)
        h[0] = self.D_u
        v = self.angle.B[:, 0].copy()
        for i in range(1, n):
            h[i] = float(self.C_u[0] @ v)
            v = self.angle.A @ v
        h[np.abs(h) < np.finfo(float).tiny] = 0.0
        return h

    def actuation_matrix(self, n: int) -> FloatArray:
        """Dense lifted :math:`G` (n × n, lower-triangular Toeplitz) — for tests and checks."""
        from scipy.linalg import toeplitz

        return np.asarray(toeplitz(self.actuation_markov(n), np.zeros(n)), dtype=float)


@dataclass(frozen=True)
class ConstrainedStep:
    """Result of one constrained update.

    Attributes
    ----------
    corrections : dict axis -> ndarray
        :math:`u^{j+1}` [rad].
    active : bool
        False when the unconstrained update satisfied every limit (fast path, no QP).
    status : str
        ``"unconstrained"``, the solver's status, or ``"failed: ..."``.
    seconds : float
        Wall time of the update [s] (assembly + solve).
    predicted_violation : dict
        :meth:`ActuationLimits.violation` of the predicted actuation of the returned update.
    info : dict
        Solver iterations and sizes.
    """

    corrections: dict[str, FloatArray]
    active: bool
    status: str
    seconds: float
    predicted_violation: dict[str, float]
    info: dict[str, Any] = field(default_factory=dict)

    def record(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays)."""
        return {
            "active": self.active,
            "status": self.status,
            "seconds": self.seconds,
            "predicted_violation_bar": self.predicted_violation,
            **self.info,
        }


class ConstrainedNormOptimalILC:
    """Norm-optimal update of all axes subject to :class:`ActuationLimits` (module docstring).

    Parameters
    ----------
    loops : mapping axis -> LoopModel
        Nominal closed loops (α and β for the pressure and rate limits).
    limits : ActuationLimits
        Limits along the trajectory (horizon N).
    solver : {"workset", "piqp", "clarabel", "osqp"}
        The working-set dual method (default, by measurement) or a sparse-QP solver (module
        docstring).
    tol : float
        Solver tolerance (relative gap / residual); 1e-8 default.
    relinearise : int
        Passes that rebuild the rate rows about the *predicted* actuation's pieces of ξ (the
        lowest bellows' hand-over as the next trial will have it) after the first solve, until
        the pieces no longer change (module docstring, "Hand-over"); 0: trial j's pieces only.
    """

    def __init__(
        self,
        loops: Mapping[str, LoopModel],
        limits: ActuationLimits,
        solver: str = "workset",
        tol: float = 1e-8,
        relinearise: int = 0,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if not loops:
            raise ValueError("at least one axis is required")
        self.loops = dict(loops)
        self.limits = limits
        self.solver = solver
        self.tol = float(tol)
        if not (isinstance(relinearise, int) and 0 <= relinearise <= 20):
            raise ValueError(f"relinearise must be an integer in [0, 20], got {relinearise!r}")
        self.relinearise = relinearise
        self._h_u = {a: m.actuation_markov(limits.n) for a, m in self.loops.items()}
        self._closed: dict[str, tuple[tuple[bytes, ...], StructuredNormOptimalILC]] = {}

    @property
    def n(self) -> int:
        """Horizon."""
        return self.limits.n

    def predict(
        self, actuation: Mapping[str, npt.ArrayLike], delta: Mapping[str, FloatArray]
    ) -> dict[str, FloatArray]:
        r"""Predicted :math:`\Delta p^{j+1} = \Delta p^j + G \Delta` [bar] (FFT, O(N log N))."""
        return {
            a: np.asarray(actuation[a], dtype=float) + toeplitz_matvec(self._h_u[a], delta[a])
            for a in self.loops
        }

    def update(
        self,
        u: Mapping[str, FloatArray],
        e: Mapping[str, FloatArray],
        actuation: Mapping[str, npt.ArrayLike],
        weights: Mapping[str, ILCWeights],
        *,
        bound: float | None = None,
        candidate: Mapping[str, FloatArray] | None = None,
        closed: Mapping[str, Any] | None = None,
    ) -> ConstrainedStep:
        """Constrained :math:`u^{j+1}` from trial j's correction, error and actuation.

        Parameters
        ----------
        u, e : mapping axis -> ndarray
            Correction [rad] and lifted error [rad] (masked samples zeroed) of trial j.
        actuation : mapping axis -> array_like
            Controller output :math:`\\Delta p^j` [bar] at samples 0..N-1 of trial j.
        weights : mapping axis -> ILCWeights
            Current weights per axis (diagonal).
        bound : float, optional
            Correction clamp [rad].
        candidate : mapping axis -> ndarray, optional
            The unconstrained update (fast path); checked first, returned if feasible.
        closed : mapping axis -> solver, optional
            Closed forms to use instead of the nominal ones (a corrected lifted model,
            :mod:`softarm.ilc.broyden`; anything with ``n``, ``solve`` and ``update``); only the
            ``workset`` solver takes them.
        """
        t0 = time.perf_counter()
        n = self.n
        dp = {a: np.asarray(actuation[a], dtype=float).reshape(-1) for a in self.loops}
        if any(v.shape != (n,) for v in dp.values()):
            raise ValueError(f"actuation must have {n} samples per axis")
        # with the gain normalisation the check at g = ±r does not bound the rate limits for the
        # factors in between (a difference of convex functions of g); only the rows do
        if candidate is not None and self.limits.gain_scaling is None:
            delta = {a: np.asarray(candidate[a], float) - u[a] for a in self.loops}
            viol = self.limits.violation(self.predict(dp, delta))
            in_bound = bound is None or all(
                float(np.max(np.abs(candidate[a]))) <= bound for a in self.loops
            )
            if in_bound and all(v <= 1e-9 for v in viol.values()):
                corr = {a: np.asarray(candidate[a], float).copy() for a in self.loops}
                return ConstrainedStep(corr, False, "unconstrained", time.perf_counter() - t0, viol)
        if closed is not None and self.solver != "workset":
            raise ValueError("a corrected lifted model needs learning.qp_solver = workset")
        at: Mapping[str, FloatArray] = dp
        passes: list[int] = []
        for _ in range(self.relinearise + 1):
            step = self._solve_once(u, e, dp, weights, bound, t0, at, closed)
            pred = self.predict(dp, {a: step.corrections[a] - u[a] for a in self.loops})
            changed = int(np.sum(active_pieces(pred) != active_pieces(at)))
            passes.append(changed)
            if changed == 0:
                break
            at = pred
        step.info["relinearise_changed_pieces"] = passes
        return step

    def _solve_once(
        self,
        u: Mapping[str, FloatArray],
        e: Mapping[str, FloatArray],
        dp: Mapping[str, FloatArray],
        weights: Mapping[str, ILCWeights],
        bound: float | None,
        t0: float,
        at: Mapping[str, FloatArray],
        closed: Mapping[str, Any] | None = None,
    ) -> ConstrainedStep:
        """One solve over the rows with the bounding pieces of ``at`` [bar]."""
        if self.solver == "workset":
            return self._update_workset(u, e, dp, weights, bound, t0, at, closed)
        qp = _assemble(self.loops, self.limits, u, e, dp, weights, bound, at)
        t_asm = time.perf_counter() - t0
        z, status, info = _SOLVE[self.solver](qp, self.tol)
        corr = {a: np.asarray(u[a], float) + z[qp.delta_index[a]] for a in self.loops}
        viol = self.limits.violation(
            self.predict(dp, {a: z[qp.delta_index[a]] for a in self.loops})
        )
        info |= {"assembly_seconds": t_asm, "variables": qp.P.shape[0], "rows": qp.A.shape[0]}
        return ConstrainedStep(corr, True, status, time.perf_counter() - t0, viol, info)

    def closed_form(self, axis: str, weights: ILCWeights) -> StructuredNormOptimalILC:
        """The factored structured closed form of ``axis`` for ``weights`` (kept while the
        weights stay the same: the factorisation is most of the cost at large N)."""
        if not weights.all_diagonal:
            raise ValueError(f"axis {axis}: the constrained update needs diagonal weights")
        diags = (weights.w_e.diag, weights.w_du.diag, weights.w_udot.diag)
        key = (*(np.asarray(d, dtype=float).tobytes() for d in diags), repr(weights.dt).encode())
        hit = self._closed.get(axis)
        if hit is None or hit[0] != key:
            hit = (key, StructuredNormOptimalILC(self.loops[axis].angle, weights))
            self._closed[axis] = hit
        return hit[1]

    def _update_workset(
        self,
        u: Mapping[str, FloatArray],
        e: Mapping[str, FloatArray],
        dp: Mapping[str, FloatArray],
        weights: Mapping[str, ILCWeights],
        bound: float | None,
        t0: float,
        at: Mapping[str, FloatArray] | None = None,
        given: Mapping[str, Any] | None = None,
    ) -> ConstrainedStep:
        """The working-set dual method of :mod:`softarm.ilc.workset` (same rows as the QP)."""
        closed = {a: self.closed_form(a, weights[a]) if given is None else given[a]
                  for a in self.loops}  # fmt: skip
        ua = {a: np.asarray(u[a], dtype=float) for a in self.loops}
        delta0 = {a: closed[a].update(ua[a], np.asarray(e[a], float)) - ua[a] for a in self.loops}
        rows = constraint_rows(self.limits, dp, tuple(self.loops), ua, bound, at)
        t_asm = time.perf_counter() - t0
        delta, info = solve_workset(rows, self._h_u, closed, delta0, self.tol)
        corr = {a: ua[a] + delta[a] for a in self.loops}
        viol = self.limits.violation(self.predict(dp, delta))
        info |= {"solver": "workset", "assembly_seconds": t_asm, "rows": rows.m}
        status = "solved" if info["working_set"] else "solved: no limit active"
        return ConstrainedStep(corr, True, status, time.perf_counter() - t0, viol, info)


def projected_certificate(
    Q: FloatArray, L: FloatArray, M: FloatArray, plants: Mapping[str, FloatArray]
) -> dict[str, Any]:
    r"""What the constrained law guarantees on each true lifted plant (module docstring).

    :math:`\sigma_M = \|F (Q - L P_t) F^{-1}\|_2` with :math:`M = F^T F` (Cholesky), the gain
    of the iteration in the :math:`M`-norm. :math:`\sigma_M < 1` on a plant: the projected
    (constrained) update is a contraction there for every convex feasible set that is the same
    in each trial, so it converges monotonically in the :math:`M`-norm to its unique fixed
    point. Returns ``{"sigma_M": {label: value}, "sigma_M_max", "worst", "monotone"}``.
    """
    from scipy.linalg import cholesky, solve_triangular

    F = cholesky(np.asarray(M, dtype=float), lower=False)  # M = Fᵀ F, F upper
    out: dict[str, float] = {}
    for label, P_t in plants.items():
        T = Q - L @ np.asarray(P_t, dtype=float)
        FT = F @ T
        # (F T) F⁻¹ = (F⁻ᵀ (F T)ᵀ)ᵀ
        G = solve_triangular(F, FT.T, trans="T").T
        out[label] = float(np.linalg.norm(G, 2)) if np.all(np.isfinite(G)) else math.inf
    worst = max(out, key=lambda k: out[k])
    return {
        "sigma_M": out,
        "sigma_M_max": out[worst],
        "worst": worst,
        "monotone": out[worst] < 1.0,
        "definition": "sigma_max of F (Q - L P_t) F^-1, M = F^T F: the gain of the projected "
        "(constrained) update in the M-norm; < 1: monotone convergence under any fixed convex "
        "feasible set",
    }


# --- QP assembly ------------------------------------------------------------------------------
@dataclass
class _QP:
    """min ½ zᵀ P z + qᵀ z  s.t.  A_eq z = 0,  l ≤ G z ≤ h (P upper triangular CSC)."""

    P: sparse.csc_matrix
    q: FloatArray
    A: sparse.csc_matrix  # equality rows
    G: sparse.csc_matrix  # inequality rows
    lo: FloatArray
    hi: FloatArray
    delta_index: dict[str, npt.NDArray[np.intp]]


def _layout(loops: Mapping[str, LoopModel], n: int) -> tuple[int, dict[str, int]]:
    """Stage width S and each axis' offset in a stage ([Δ_a,k, x_a,k+1, δp_a,k] blocks)."""
    offsets, s = {}, 0
    for a, m in loops.items():
        offsets[a] = s
        s += 2 + m.order
    return s, offsets


def _selectors(
    loops: Mapping[str, LoopModel], n: int
) -> tuple[
    int, dict[str, sparse.csr_matrix], dict[str, sparse.csr_matrix], dict[str, sparse.csr_matrix]
]:
    """Sparse selections of Δ_a, of the stacked x_a,1..N and of δp_a (rows × nvar)."""
    s, off = _layout(loops, n)
    nvar = n * s
    k = np.arange(n)
    sel_d, sel_x, sel_p = {}, {}, {}
    for a, m in loops.items():
        nx = m.order
        cols_d = k * s + off[a]
        sel_d[a] = sparse.csr_matrix((np.ones(n), (k, cols_d)), shape=(n, nvar))
        cols_x = (cols_d[:, None] + 1 + np.arange(nx)).reshape(-1)
        sel_x[a] = sparse.csr_matrix(
            (np.ones(n * nx), (np.arange(n * nx), cols_x)), shape=(n * nx, nvar)
        )
        sel_p[a] = sparse.csr_matrix((np.ones(n), (k, cols_d + 1 + nx)), shape=(n, nvar))
    return nvar, sel_d, sel_x, sel_p


def _assemble(
    loops: Mapping[str, LoopModel],
    limits: ActuationLimits,
    u: Mapping[str, FloatArray],
    e: Mapping[str, FloatArray],
    dp: Mapping[str, FloatArray],
    weights: Mapping[str, ILCWeights],
    bound: float | None,
    at: Mapping[str, FloatArray] | None = None,
) -> _QP:
    """The banded QP of the module docstring (all axes, one stage after the other)."""
    n = limits.n
    nvar, sel_d, sel_x, sel_p = _selectors(loops, n)
    P = sparse.csr_matrix((nvar, nvar))
    q = np.zeros(nvar)
    eq, ddp = [], {}
    shift = sparse.eye(n, k=-1, format="csr")
    for a, m in loops.items():
        w = weights[a]
        if not w.all_diagonal:
            raise ValueError(f"axis {a}: the constrained update needs diagonal weights")
        assert w.w_e.diag is not None and w.w_du.diag is not None and w.w_udot.diag is not None
        A, B, C = m.angle.A, m.angle.B, m.angle.C
        D = w.difference()
        DtWD = D.T @ sparse.diags(w.w_udot.diag) @ D
        H = sparse.diags(w.w_du.diag) + DtWD
        Wx = sparse.kron(sparse.diags(w.w_e.diag), sparse.csr_matrix(C.T @ C))
        P = P + sel_d[a].T @ H @ sel_d[a] + sel_x[a].T @ Wx @ sel_x[a]
        ua, ea = np.asarray(u[a], float), np.asarray(e[a], float)
        q += sel_d[a].T @ (DtWD @ ua)
        q -= sel_x[a].T @ np.kron(w.w_e.diag * ea, C[0])
        dyn = sparse.kron(sparse.eye(n), sparse.eye(m.order)) - sparse.kron(shift, A)
        eq.append(dyn @ sel_x[a] - sparse.kron(sparse.eye(n), B) @ sel_d[a])
        # δΔp_k = C_u x_k + D_u Δ_k  (x_0 = 0) as its own variable, so that every limit row
        # touches only δp (a few entries) instead of the states: much less fill in the KKT.
        eq.append(sel_p[a] - sparse.kron(shift, m.C_u) @ sel_x[a] - m.D_u * sel_d[a])
        ddp[a] = sel_p[a]
    rows = constraint_rows(limits, dp, tuple(loops), u, bound, at)
    S_p = sparse.vstack([ddp[a] for a in loops], format="csr")
    S_d = sparse.vstack([sel_d[a] for a in loops], format="csr")
    G = (rows.R_p @ S_p + rows.R_d @ S_d).tocsc()
    return _QP(
        sparse.triu(P, format="csc"),
        q,
        sparse.vstack(eq, format="csc"),
        G,
        rows.lo,
        rows.hi,
        {a: sel_d[a].indices.astype(np.intp) for a in loops},
    )


# --- solvers ----------------------------------------------------------------------------------
def _solve_clarabel(qp: _QP, tol: float) -> tuple[FloatArray, str, dict[str, Any]]:
    import clarabel

    m_eq = qp.A.shape[0]
    two = np.isfinite(qp.lo)  # one-sided rows (lo = -inf) get no lower row
    A = sparse.vstack([qp.A, qp.G, -qp.G[np.flatnonzero(two)]], format="csc")
    b = np.concatenate([np.zeros(m_eq), qp.hi, -qp.lo[two]])
    cones = [clarabel.ZeroConeT(m_eq), clarabel.NonnegativeConeT(A.shape[0] - m_eq)]
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = tol
    sol = clarabel.DefaultSolver(qp.P, qp.q, A, b, cones, s).solve()
    status = str(sol.status).split(".")[-1]
    if status not in ("Solved", "AlmostSolved"):
        raise ConstrainedSolveError(f"clarabel: {status}")
    return (
        np.asarray(sol.x, dtype=float),
        status,
        {"solver": "clarabel", "iterations": sol.iterations},
    )


def _solve_osqp(qp: _QP, tol: float) -> tuple[FloatArray, str, dict[str, Any]]:
    import osqp

    A = sparse.vstack([qp.A, qp.G], format="csc")
    z = np.zeros(qp.A.shape[0])
    prob = osqp.OSQP()
    prob.setup(
        qp.P,
        qp.q,
        A,
        np.concatenate([z, qp.lo]),
        np.concatenate([z, qp.hi]),
        verbose=False,
        eps_abs=tol,
        eps_rel=tol,
        max_iter=200_000,
        polishing=True,
    )
    res = prob.solve()
    status = str(res.info.status)
    if "solved" not in status or "inaccurate" in status:
        raise ConstrainedSolveError(f"osqp: {status}")
    return np.asarray(res.x, dtype=float), status, {"solver": "osqp", "iterations": res.info.iter}


def _solve_piqp(qp: _QP, tol: float) -> tuple[FloatArray, str, dict[str, Any]]:
    import piqp

    s = piqp.SparseSolver()
    s.settings.verbose = False
    s.settings.eps_abs = s.settings.eps_rel = tol
    s.setup(qp.P, qp.q, qp.A, np.zeros(qp.A.shape[0]), qp.G, qp.lo, qp.hi)
    status = str(s.solve()).split(".")[-1]
    if status != "PIQP_SOLVED":
        raise ConstrainedSolveError(f"piqp: {status}")
    return (
        np.asarray(s.result.x, dtype=float),
        status,
        {"solver": "piqp", "iterations": s.result.info.iter},
    )


_SOLVE = {"clarabel": _solve_clarabel, "osqp": _solve_osqp, "piqp": _solve_piqp}
