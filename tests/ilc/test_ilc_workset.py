"""The working-set dual solver: same rows as the sparse QP, same solution as PIQP, full KKT.

Problem: the benchmark's (``benchmarks/ilc_constrained.py``): the realised closed loop of the
default config on a constant LPV model, a 60° move in 0.3 s repeated along the horizon, limits
p_max 3 bar, |Δp| 2.5 bar, venting 4 bar/s and filling 8 bar/s, so that the rate limit binds.
The KKT check is independent of both solvers: dense M and dense rows (from the lifted G),
multipliers recovered by non-negative least squares on the rows active at the solution.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

from softarm.ilc import lifted_matrix
from softarm.ilc.constrained import (
    ActuationLimits,
    ConstrainedNormOptimalILC,
    ConstrainedSolveError,
    _assemble,
    _selectors,
    constraint_rows,
)
from softarm.ilc.lifted import markov_parameters, toeplitz_matvec
from softarm.ilc.workset import solve_workset
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.simconfig import load_config
from softarm.tasks import learning as lt
from softarm.tasks import track_experiment as te

AXES = ("alpha", "beta")


def case(n: int, bound: float | None = None):  # type: ignore[no-untyped-def]
    cfg = load_config()
    params = {"eta": 7.98, "T": 0.00318, "d": 0.1346, "k": 9.39}
    ax = AxisModel(**{k: ParamPolynomial((v,)) for k, v in params.items()})
    m = LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)
    fb = te.feedback_config(cfg, m)
    loops = {a: lt.loop_model(m, fb, a) for a in AXES}
    w = lt.make_weights(n, fb.dt_s, cfg.learning)
    phase = np.mod(np.arange(n) * fb.dt_s, 1.2) / 0.3
    r = np.radians(60.0) * (np.clip(phase, 0, 1) - np.clip(phase - 2, 0, 1) - 0.5)
    ref = {"alpha": r, "beta": 0.1 * r}
    u = {a: np.zeros(n) for a in AXES}
    e = {a: ref[a] - toeplitz_matvec(markov_parameters(loops[a].angle, n), ref[a]) for a in AXES}
    dp = {a: toeplitz_matvec(loops[a].actuation_markov(n), ref[a]) for a in AXES}
    lim = ActuationLimits(np.full(n, 1.0), 3.0, 1.5, 4.0, 0.05, fb.dt_s, 8.0)  # with a 1.5 bar cap
    return loops, lim, u, e, dp, {a: w for a in AXES}


def test_workset_evaluates_exactly_the_rows_of_the_sparse_qp() -> None:
    """QP rows G z (z: Δ, the simulated states and δp) equal the matrix-free rows of Δ."""
    n = 141
    loops, lim, u, e, dp, w = case(n)
    u = {a: 0.01 * np.sin(np.arange(n) / 7.0 + i) for i, a in enumerate(AXES)}
    qp = _assemble(loops, lim, u, e, dp, w, bound=0.3)
    rows = constraint_rows(lim, dp, AXES, u, bound=0.3)
    assert np.array_equal(qp.lo, rows.lo) and np.array_equal(qp.hi, rows.hi)
    rng = np.random.default_rng(0)
    nvar, sel_d, sel_x, sel_p = _selectors(loops, n)
    z = np.zeros(nvar)
    delta = {a: rng.normal(size=n) for a in AXES}
    for a, lp in loops.items():
        x, xs, ps = np.zeros(lp.order), [], []
        for k in range(n):
            ps.append(lp.C_u[0] @ x + lp.D_u * delta[a][k])
            x = lp.angle.A @ x + lp.angle.B[:, 0] * delta[a][k]
            xs.append(x)
        z += sel_d[a].T @ delta[a] + sel_x[a].T @ np.concatenate(xs) + sel_p[a].T @ np.array(ps)
    assert np.max(np.abs(qp.A @ z)) < 1e-9  # z satisfies the QP's dynamics
    d = np.concatenate([delta[a] for a in AXES])
    dpv = np.concatenate([toeplitz_matvec(loops[a].actuation_markov(n), delta[a]) for a in AXES])
    matrix_free = rows.R_p @ dpv + rows.R_d @ d
    assert rows.m == qp.G.shape[0] > 0
    assert np.max(np.abs(qp.G @ z - matrix_free)) < 1e-9 * max(1.0, np.max(np.abs(matrix_free)))


def _dense_kkt(loops, lim, u, e, dp, w, bound, delta):  # type: ignore[no-untyped-def]
    """(max violation, relative stationarity residual, active rows) of the full QP at Δ."""
    n = lim.n
    Ms, bs, Gs = [], [], []
    for a in AXES:
        P = lifted_matrix(loops[a].angle, n)
        D = w[a].difference().toarray()
        DtWD = D.T @ np.diag(w[a].w_udot.diag) @ D
        Ms.append(P.T @ np.diag(w[a].w_e.diag) @ P + np.diag(w[a].w_du.diag) + DtWD)
        bs.append(P.T @ (w[a].w_e.diag * e[a]) - DtWD @ u[a])
        Gs.append(loops[a].actuation_matrix(n))
    Z = np.zeros((n, n))
    M, b = np.block([[Ms[0], Z], [Z, Ms[1]]]), np.concatenate(bs)
    rows = constraint_rows(lim, dp, AXES, u, bound)
    A = rows.R_p @ np.block([[Gs[0], Z], [Z, Gs[1]]]) + rows.R_d.toarray()
    x = np.concatenate([delta[a] for a in AXES])
    g = A @ x
    viol = float(max(np.max(g - rows.hi), np.max(rows.lo - g)))
    up, dn = g >= rows.hi - 1e-7, g <= rows.lo + 1e-7
    Aa = np.hstack([-A[up].T, A[dn].T])
    _, res = nnls(Aa, M @ x - b, maxiter=50 * Aa.shape[1] + 100)
    return viol, res / np.linalg.norm(b), int(up.sum() + dn.sum())


@pytest.mark.parametrize(("n", "bound"), [(141, None), (141, 0.1), (1000, None)])
def test_workset_equals_piqp_and_satisfies_the_full_kkt(n: int, bound: float | None) -> None:
    loops, lim, u, e, dp, w = case(n)
    ws = ConstrainedNormOptimalILC(loops, lim, "workset", tol=1e-9).update(u, e, dp, w, bound=bound)
    pq = ConstrainedNormOptimalILC(loops, lim, "piqp", tol=1e-10).update(u, e, dp, w, bound=bound)
    delta = {a: ws.corrections[a] - u[a] for a in AXES}
    diff = max(float(np.max(np.abs(ws.corrections[a] - pq.corrections[a]))) for a in AXES)
    # both solve the same strictly convex QP to ~1e-9 in its rows; the brief's figure is 1e-6
    assert diff < 1e-6
    viol, res, n_active = _dense_kkt(loops, lim, u, e, dp, w, bound, delta)
    assert n_active > 0 and ws.info["working_set"] > 0  # the limits really bind
    assert viol <= 1e-9  # primal feasible to the solver's tolerance [bar / rad]
    # stationarity with sign-constrained multipliers on the active rows: exact up to the
    # KKT solve's rounding and the 1e-9 complementarity tolerance
    assert res < 1e-6
    assert ws.info["natural_residual"] <= 1e-9


def test_workset_without_active_limits_returns_the_closed_form() -> None:
    n = 141
    loops, _, u, e, dp, w = case(n)
    loose = ActuationLimits(np.full(n, 1.0), 20.0, 10.0, 1e4, 0.0, 0.02)
    c = ConstrainedNormOptimalILC(loops, loose, "workset")
    st = c.update(u, e, dp, w)
    for a in AXES:
        closed = c.closed_form(a, w[a]).update(u[a], e[a])
        assert np.array_equal(st.corrections[a], closed)
    assert st.info["working_set"] == 0 and st.status == "solved: no limit active"


def test_workset_raises_when_its_iteration_cap_is_hit() -> None:
    n = 141
    loops, lim, u, e, dp, w = case(n)
    c = ConstrainedNormOptimalILC(loops, lim, "workset")
    closed = {a: c.closed_form(a, w[a]) for a in AXES}
    d0 = {a: closed[a].update(u[a], e[a]) - u[a] for a in AXES}
    rows = constraint_rows(lim, dp, AXES, u)
    h_u = {a: loops[a].actuation_markov(n) for a in AXES}
    with pytest.raises(ConstrainedSolveError, match="no convergence in 1 steps"):
        solve_workset(rows, h_u, closed, d0, 1e-9, max_iter=1)
