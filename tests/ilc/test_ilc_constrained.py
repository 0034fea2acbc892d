"""Constrained norm-optimal ILC: optimality (KKT) against a dense condensed reference, limits,
the fast path, and monotonicity where the projected certificate holds.

Reference: the dense condensed QP in Δ = u^{j+1} - u^j (per axis M_a = P_aᵀ W_e P_a + H_a,
b_a = P_aᵀ W_e e_a - Dᵀ W_u̇ D u_a; rows G Δ from the dense lifted actuation matrices), built
independently of the sparse state-space assembly. A point is optimal for that convex QP iff the
KKT conditions hold: it is feasible, and M Δ - b + Gᵀ λ = 0 with λ ≥ 0 on upper-active rows,
λ ≤ 0 on lower-active rows and λ = 0 on inactive rows. The multipliers are recovered by
non-negative least squares on the active rows, so the test fails if no valid multiplier exists.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import nnls

from softarm.ilc import ILCWeights, NormOptimalILC, closed_loop_example, lifted_matrix
from softarm.ilc.constrained import (
    PAIRWISE,
    PIECES,
    ActuationLimits,
    ConstrainedNormOptimalILC,
    LoopModel,
    bellows_above_pbar,
    projected_certificate,
)

N, DT = 60, 0.02
AXES = ("alpha", "beta")


def loops() -> dict[str, LoopModel]:
    # Paper closed loop κη/(T s² + s + κη) with the "controller output" κ (r − y) [bar].
    out = {}
    for a, ke, kappa in (("alpha", 20.0, 1.0), ("beta", 15.0, 0.8)):
        sys = closed_loop_example(ke, 0.05, DT, a)
        out[a] = LoopModel(sys, np.array([[-kappa, 0.0]]), kappa)
    return out


def problem(seed: int = 0):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    e = {"alpha": 0.5 * np.sin(6 * t), "beta": 0.2 * np.cos(5 * t) + 0.01 * rng.normal(size=N)}
    u = {a: 0.05 * rng.normal(size=N) for a in AXES}
    dp = {"alpha": 0.8 * np.sin(6 * t), "beta": 0.3 * np.cos(5 * t)}
    w = ILCWeights.create(N, DT, 1.0, 0.05, 3e-5)
    return u, e, dp, {a: w for a in AXES}


def limits(rate: float | None = 3.0, p_max: float | None = 2.0) -> ActuationLimits:
    return ActuationLimits(np.full(N, 1.0), p_max, 1.2, rate, 0.0, DT)


def dense_reference(lp, u, e, dp, weights, lim, bound):  # type: ignore[no-untyped-def]
    """(M, b, G, lo, hi) of the condensed QP over Δ = [Δ_α, Δ_β]."""
    Ms, bs, Gs = [], [], {}
    for a in AXES:
        w = weights[a]
        P = lifted_matrix(lp[a].angle, N)
        D = w.difference().toarray()
        DtWD = D.T @ np.diag(w.w_udot.diag) @ D
        Ms.append(P.T @ np.diag(w.w_e.diag) @ P + np.diag(w.w_du.diag) + DtWD)
        bs.append(P.T @ (w.w_e.diag * e[a]) - DtWD @ u[a])
        Gs[a] = lp[a].actuation_matrix(N)
    Z = np.zeros((N, N))
    M = np.block([[Ms[0], Z], [Z, Ms[1]]])
    b = np.concatenate(bs)
    rows, lo, hi = [], [], []
    lim_dp = lim.dp_limit_bar - lim.margin_bar
    rows += [np.hstack([Gs["alpha"], Z]), np.hstack([Z, Gs["beta"]])]
    lo += [-lim_dp - dp["alpha"], -lim_dp - dp["beta"]]
    hi += [lim_dp - dp["alpha"], lim_dp - dp["beta"]]
    for s in PAIRWISE:
        g = np.hstack([s[0] * Gs["alpha"], s[1] * Gs["beta"]])
        d0 = s[0] * dp["alpha"] + s[1] * dp["beta"]
        if lim.level_bound() is not None:
            rows.append(g)
            lo.append(-lim.level_bound() - d0)
            hi.append(lim.level_bound() - d0)
    if lim.rate_bounds() is not None:
        rise, fall = lim.rate_bounds()
        v = np.vstack([dp["alpha"], dp["beta"]])
        for pieces in PIECES:
            act = pieces[np.argmax(pieces @ v, axis=0)]  # (N, 2) active piece of trial j
            for k in range(N - 1):
                for piece in pieces:
                    # rise and fall rows of samples (k, k+1), written out row by row
                    for i0, c0, i1, c1, bnd in (
                        (k + 1, piece, k, act[k], rise[k]),
                        (k, piece, k + 1, act[k + 1], fall[k]),
                    ):
                        row = np.zeros(2 * N)
                        row[:N] = c0[0] * Gs["alpha"][i0] - c1[0] * Gs["alpha"][i1]
                        row[N:] = c0[1] * Gs["beta"][i0] - c1[1] * Gs["beta"][i1]
                        rows.append(row[None, :])
                        hi.append(np.array([bnd - (c0 @ v[:, i0] - c1 @ v[:, i1])]))
                        lo.append(np.array([-np.inf]))
    rows.append(np.eye(2 * N))
    lo.append(-bound - np.concatenate([u[a] for a in AXES]))
    hi.append(bound - np.concatenate([u[a] for a in AXES]))
    return M, b, np.vstack(rows), np.concatenate(lo), np.concatenate(hi)


def kkt_residual(M, b, G, lo, hi, x, act_tol):  # type: ignore[no-untyped-def]
    """Relative stationarity residual with sign-constrained multipliers on the active rows."""
    g = G @ x
    up, dn = g >= hi - act_tol, g <= lo + act_tol
    # M x − b = −Gᵀ λ,  λ = λ_up − λ_dn, both ≥ 0, supported on the active rows
    A = np.hstack([-G[up].T, G[dn].T])
    grad = M @ x - b
    _, res = (
        nnls(A, grad, maxiter=50 * A.shape[1] + 100) if A.size else (None, np.linalg.norm(grad))
    )
    return res / np.linalg.norm(b), int(up.sum() + dn.sum())


@pytest.mark.parametrize("solver", ["clarabel", "osqp", "piqp", "workset"])
def test_qp_solution_satisfies_kkt_of_the_dense_condensed_problem(solver: str) -> None:
    lp, lim = loops(), limits()
    u, e, dp, w = problem()
    # OSQP (first order) reports "inaccurate" at 1e-9 on this problem; it is polished onto
    # its active set, so 1e-7 is enough for the same KKT check
    c = ConstrainedNormOptimalILC(lp, lim, solver, tol=1e-7 if solver == "osqp" else 1e-9)
    bound = 0.5
    step = c.update(u, e, dp, w, bound=bound)
    x = np.concatenate([step.corrections[a] - u[a] for a in AXES])
    M, b, G, lo, hi = dense_reference(lp, u, e, dp, w, lim, bound)
    # feasibility: solver tolerance 1e-9 on rows of size O(1) bar, a 1e-6 bar slack is ample
    assert np.all(G @ x <= hi + 1e-6) and np.all(G @ x >= lo - 1e-6)
    res, n_active = kkt_residual(M, b, G, lo, hi, x, act_tol=1e-6)
    assert n_active > 0  # the case must really be constrained (the rate limit binds)
    # an interior-point solution at tol 1e-9 is stationary to ~1e-6 relative after the active
    # set is recovered with a 1e-6 slack (OSQP is polished onto its active set)
    assert res < 1e-5
    assert step.active and max(step.predicted_violation.values()) < 1e-6


def test_solvers_agree_and_minimise_the_cost_among_feasible_points() -> None:
    lp, lim = loops(), limits()
    u, e, dp, w = problem(1)
    sols = {}
    for s in ("clarabel", "osqp", "piqp", "workset"):
        tol = 1e-7 if s == "osqp" else 1e-9
        st = ConstrainedNormOptimalILC(lp, lim, s, tol=tol).update(u, e, dp, w)
        sols[s] = np.concatenate([st.corrections[a] for a in AXES])
    ref = sols["piqp"]
    for s, x in sols.items():
        assert np.max(np.abs(x - ref)) < 1e-4 * np.max(np.abs(ref)), s
    M, b, G, lo, hi = dense_reference(lp, u, e, dp, w, lim, bound=10.0)
    u0 = np.concatenate([u[a] for a in AXES])

    def cost(d: np.ndarray) -> float:
        return float(0.5 * d @ M @ d - b @ d)

    best = cost(ref - u0)
    rng = np.random.default_rng(3)
    for _ in range(200):  # feasible perturbations never do better
        d = ref - u0 + 1e-3 * rng.normal(size=ref.size)
        g = G @ d
        if np.all(g <= hi) and np.all(g >= lo):
            assert cost(d) >= best - 1e-9


def test_fast_path_returns_the_closed_form_when_no_limit_is_hit() -> None:
    lp = loops()
    u, e, dp, w = problem()
    lim = ActuationLimits(np.full(N, 1.0), 20.0, 10.0, 1e4, 0.0, DT)  # loose
    c = ConstrainedNormOptimalILC(lp, lim)
    unc = {a: NormOptimalILC.from_system(lp[a].angle, w[a]).update(u[a], e[a]) for a in AXES}
    fast = c.update(u, e, dp, w, candidate=unc)
    assert not fast.active and fast.status == "unconstrained"
    for a in AXES:
        assert np.array_equal(fast.corrections[a], unc[a])
    qp = c.update(u, e, dp, w)  # the QP without the fast path: the same minimiser
    for a in AXES:
        scale = np.max(np.abs(unc[a] - u[a]))
        assert np.max(np.abs(qp.corrections[a] - unc[a])) < 1e-5 * scale


def test_pairwise_rows_and_pieces_give_the_bellows_pressures() -> None:
    from softarm.allocation import max_pressure, xi

    rng = np.random.default_rng(0)
    dpa, dpb = rng.uniform(-2, 2, 500), rng.uniform(-2, 2, 500)
    d = PAIRWISE @ np.vstack([dpa, dpb])
    pbar = 1.0
    assert np.allclose(max_pressure(pbar, dpa, dpb), pbar + np.max(np.abs(d), axis=0))
    assert np.allclose(pbar + bellows_above_pbar(dpa, dpb), np.vstack(xi(pbar, dpa, dpb)))


def test_rate_rows_are_sufficient_for_the_true_bellows_rates() -> None:
    """The linearised (sequential convex) rate rows only shrink the set: the true bellows
    rates of the QP's predicted actuation respect the limits, whatever pieces were chosen."""
    lp = loops()
    u, e, dp, w = problem(2)
    lim = ActuationLimits(np.full(N, 1.0), 2.5, 1.5, 2.0, 0.0, DT, 5.0)
    c = ConstrainedNormOptimalILC(lp, lim, "piqp", tol=1e-10)
    st = c.update(u, e, dp, w)
    pred = c.predict(dp, {a: st.corrections[a] - u[a] for a in AXES})
    f = bellows_above_pbar(pred["alpha"], pred["beta"])
    assert np.max(np.diff(f, axis=1)) <= 5.0 * DT + 1e-8
    assert np.max(-np.diff(f, axis=1)) <= 2.0 * DT + 1e-8


def test_projected_certificate_exact_model_is_monotone_and_cost_never_grows() -> None:
    """Exact model, W_u̇ = 0: σ_M < 1 and ‖e‖_{W_e} never grows under active constraints."""
    lp = loops()
    w = ILCWeights.create(N, DT, 1.0, 0.05, 0.0)
    P = {a: lifted_matrix(lp[a].angle, N) for a in AXES}
    G = {a: lp[a].actuation_matrix(N) for a in AXES}
    for a in AXES:
        s = NormOptimalILC(P[a], w)
        Q, L = s.learning_matrices()
        M = P[a].T @ P[a] + w.w_du.matrix()
        cert = projected_certificate(Q, L, M, {"exact": P[a]})
        assert cert["monotone"] and cert["sigma_M_max"] < 1.0
    lim = limits(rate=2.0, p_max=1.6)
    c = ConstrainedNormOptimalILC(lp, lim, "piqp", tol=1e-10)
    t = np.arange(N + 1) * DT
    r = {"alpha": np.radians(40) * np.clip(t / 0.4, 0, 1), "beta": np.radians(10) * t / t[-1]}
    u = {a: np.zeros(N) for a in AXES}
    norms, active = [], 0
    for _ in range(12):
        e = {a: r[a][1:] - P[a] @ (r[a][:N] + u[a]) for a in AXES}
        dp = {a: G[a] @ (r[a][:N] + u[a]) - (G[a] @ np.ones(N)) * r[a][0] for a in AXES}
        norms.append(float(np.sqrt(sum(e[a] @ e[a] for a in AXES))))
        st = c.update(u, e, dp, {a: w for a in AXES})
        active += st.active
        assert max(st.predicted_violation.values()) < 1e-6
        u = st.corrections
    assert active >= 6  # the limits really bind
    # proximal-point step: non-increasing; 1e-9 relative covers the solver tolerance
    assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(norms))


def test_pbar_path_is_checked_against_the_fill_rate_rising_and_the_vent_rate_falling() -> None:
    # p̄ steps of 0.1 bar per 20 ms sample = 5 bar/s: within a 8 bar/s fill, beyond a 4 bar/s vent
    up = 1.0 + 0.1 * np.minimum(np.arange(N), 5)
    ActuationLimits(up, 3.0, None, 4.0, 0.0, DT, 8.0)  # rising by filling: feasible
    with pytest.raises(ValueError, match="filling rate limit"):
        ActuationLimits(up, 3.0, None, 8.0, 0.0, DT, 4.0)
    with pytest.raises(ValueError, match="venting rate limit"):
        ActuationLimits(up[::-1].copy(), 3.0, None, 4.0, 0.0, DT, 8.0)
