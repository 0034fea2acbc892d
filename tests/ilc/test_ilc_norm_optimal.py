"""The dense closed form is the minimiser of the stated cost and learns monotonically."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_cases import DT, N, serial_output
from scipy.linalg import sqrtm
from scipy.optimize import minimize

from softarm.ilc import (
    ILCWeights,
    NormOptimalILC,
    closed_loop_example,
    lifted_matrix,
    output_window,
)
from softarm.ilc.weights import difference_operator


def random_problem(n: int, seed: int):
    rng = np.random.default_rng(seed)
    sys = closed_loop_example(rng.uniform(10, 30), rng.uniform(0.01, 0.04), DT)
    P = lifted_matrix(sys, n)
    X = rng.normal(size=(n, n - 2))
    w_e = X @ X.T / n  # full, rank-deficient PSD
    Y = rng.normal(size=(n, n))
    w_du = Y @ Y.T / n + 0.1 * np.eye(n)  # full PD
    w_ud = rng.uniform(0, 1e-3, n)  # time-varying diagonal
    weights = ILCWeights.create(n, DT, w_e, w_du, w_ud)
    return P, weights, rng.normal(size=n), rng.normal(size=n)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_update_equals_stacked_least_squares_minimiser(seed):
    """Independent route: J = ½‖R v − b‖² with R stacked from the weight square roots."""
    n = 12
    P, w, u, e = random_problem(n, seed)
    solver = NormOptimalILC(P, w)
    Se = np.real(sqrtm(w.w_e.matrix()))
    Sdu = np.real(sqrtm(w.w_du.matrix()))
    Sud = np.diag(np.sqrt(w.w_udot.diag))
    D = difference_operator(n, DT).toarray()
    R = np.vstack([Se @ P, Sdu, Sud @ D])
    b = np.concatenate([Se @ (e + P @ u), Sdu @ u, np.zeros(n)])
    v_ls = np.linalg.lstsq(R, b, rcond=None)[0]
    v = solver.update(u, e)
    # Both are backward-stable solves of a problem with cond(R) ≲ 1e3: agreement to ~1e-12.
    np.testing.assert_allclose(v, v_ls, rtol=1e-9, atol=1e-10)
    # The residual form matches the cost exactly (same quadratic, constant dropped).
    assert solver.cost(v, u, e) == pytest.approx(0.5 * np.sum((R @ v - b) ** 2), rel=1e-10)


def test_update_equals_generic_optimiser_minimum():
    n = 10
    P, w, u, e = random_problem(n, 7)
    solver = NormOptimalILC(P, w)
    v = solver.update(u, e)
    res = minimize(lambda x: solver.cost(x, u, e), u, method="BFGS", options={"gtol": 1e-10})
    # BFGS on a quadratic with cond ~1e3 stops within ~1e-6 of the minimiser; the closed form
    # must never be beaten.
    np.testing.assert_allclose(v, res.x, atol=1e-5)
    assert solver.cost(v, u, e) <= res.fun + 1e-12
    rng = np.random.default_rng(3)
    for _ in range(20):
        d = rng.normal(size=n) * 1e-3
        assert solver.cost(v + d, u, e) > solver.cost(v, u, e)


def test_learning_matrices_reproduce_update_and_exact_model_contraction():
    n = 30
    P, w, u, e = random_problem(n, 4)
    solver = NormOptimalILC(P, w)
    Q, L = solver.learning_matrices()
    np.testing.assert_allclose(Q @ u + L @ e, solver.update(u, e), atol=1e-10)
    w0 = ILCWeights.create(n, DT, w.w_e.matrix(), w.w_du.matrix(), 0.0)
    Q0, L0 = NormOptimalILC(P, w0).learning_matrices()
    M0 = P.T @ w0.w_e.matrix() @ P + w0.w_du.matrix()
    # With W_u̇ = 0: Q - L P = M⁻¹ W_Δu.
    np.testing.assert_allclose(Q0 - L0 @ P, np.linalg.solve(M0, w0.w_du.matrix()), atol=1e-10)


def run_exact(solver: NormOptimalILC, P, r, iters):
    u = np.zeros(N)
    norms, us = [], []
    for _ in range(iters):
        e = output_window(r, N) - serial_output(P, r, u)
        norms.append(np.linalg.norm(e))
        us.append(u)
        u = solver.update(u, e)
    return np.array(norms), us


def test_exact_model_error_decreases_at_every_iteration(P, reference):
    # W_u̇ = 0, scalar weights: e^{j+1} = w_du (w_e P Pᵀ + w_du I)⁻¹ e^j, a symmetric contraction.
    w = ILCWeights.create(N, DT, w_e=1.0, w_du=1e-3)
    norms, _ = run_exact(NormOptimalILC(P, w), P, reference, 40)
    assert norms[0] > np.radians(1.0)  # iteration 0 has a real error to learn away
    for j in range(1, norms.size):
        assert norms[j] < norms[j - 1], f"error grew at iteration {j}"
    assert norms[-1] < 0.01 * norms[0]


def test_exact_model_with_derivative_weight_converges_monotonically_in_correction(P, reference):
    # With W_u̇ ≠ 0 the error settles at e* ≠ 0; the correction error contracts with
    # T = w_du M⁻¹ (symmetric, eigenvalues in (0, 1)), so ‖u^j − u*‖ decreases at every step.
    w = ILCWeights.create(N, DT, w_e=1.0, w_du=1e-3, w_udot=1e-5)
    solver = NormOptimalILC(P, w)
    Q, L = solver.learning_matrices()
    r_out = output_window(reference, N)
    u_star = np.linalg.solve(np.eye(N) - Q + L @ P, L @ (r_out - P @ reference[:N]))
    _, us = run_exact(solver, P, reference, 40)
    dist = [np.linalg.norm(u - u_star) for u in us]
    # Stop once at the rounding floor of u* (solve with cond(I - T) ≲ 1e3: ~1e-12 relative).
    floor = 1e-10 * dist[0]
    checked = 0
    for j in range(1, len(dist)):
        if dist[j - 1] > floor:
            assert dist[j] < dist[j - 1], f"correction error grew at iteration {j}"
            checked += 1
    assert checked >= 5


def test_shape_errors():
    P = np.eye(4)
    with pytest.raises(ValueError, match="P must be 5×5"):
        NormOptimalILC(P, ILCWeights.create(5, DT, 1.0, 1.0))
    s = NormOptimalILC(P, ILCWeights.create(4, DT, 1.0, 1.0))
    with pytest.raises(ValueError, match="e must have shape"):
        s.update(np.zeros(4), np.zeros(3))
