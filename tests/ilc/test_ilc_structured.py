"""The banded LQ/KKT solver equals the dense closed form without forming N × N matrices."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ilc_cases import DT

from softarm.ilc import (
    DiscreteSISO,
    ILCWeights,
    NormOptimalILC,
    StructuredNormOptimalILC,
    closed_loop_example,
)

# Both solvers are backward stable; their difference is bounded by ~cond(M)·eps·‖u‖. The weights
# below keep cond(M) ≲ 1e6 (w_du ≥ 1e-3, w_e ≤ 2, |P| ≤ 1, 4·w_udot/Ts² ≤ 10), so 1e-9 relative
# has three orders of margin and would still catch any wrong sign, index or missing term (O(1)).
RTOL = 1e-9


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def weights(n: int, rng: np.random.Generator) -> ILCWeights:
    return ILCWeights.create(
        n,
        DT,
        w_e=rng.uniform(0.0, 2.0, n),
        w_du=rng.uniform(1e-3, 1e-1, n),
        w_udot=rng.uniform(0.0, 1e-3, n),
    )


@pytest.mark.parametrize("n", [2, 3, 17, 139, 600])
def test_structured_update_equals_dense(plant, n):
    rng = np.random.default_rng(n)
    w = weights(n, rng)
    assert np.any(w.w_udot.diag > 0)
    dense = NormOptimalILC.from_system(plant, w)
    fast = StructuredNormOptimalILC(plant, w)
    for _ in range(3):
        u, e = rng.normal(size=n), rng.normal(size=n)
        assert rel_err(fast.update(u, e), dense.update(u, e)) < RTOL
        b = rng.normal(size=n)
        assert rel_err(fast.solve(b), dense.solve(b)) < RTOL


def test_matrix_free_product_equals_dense_M(plant):
    n = 80
    rng = np.random.default_rng(5)
    w = weights(n, rng)
    P = NormOptimalILC.from_system(plant, w).P
    M = P.T @ np.diag(w.w_e.diag) @ P + np.diag(w.w_du.diag) + w.derivative_penalty()
    v = rng.normal(size=n)
    np.testing.assert_allclose(StructuredNormOptimalILC(plant, w).matvec(v), M @ v, atol=1e-10)


def test_refinement_keeps_the_solution(plant):
    n = 300
    rng = np.random.default_rng(6)
    w = weights(n, rng)
    u, e = rng.normal(size=n), rng.normal(size=n)
    a = StructuredNormOptimalILC(plant, w, refine=0).update(u, e)
    b = StructuredNormOptimalILC(plant, w, refine=2).update(u, e)
    assert rel_err(a, b) < RTOL


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    kappa_eta=st.floats(5.0, 40.0),
    T=st.floats(0.005, 0.05),
    n=st.integers(2, 60),
    seed=st.integers(0, 2**31 - 1),
)
def test_structured_equals_dense_property(kappa_eta, T, n, seed):
    sys = closed_loop_example(kappa_eta, T, DT)
    rng = np.random.default_rng(seed)
    w = weights(n, rng)
    u, e = rng.normal(size=n), rng.normal(size=n)
    dense = NormOptimalILC.from_system(sys, w).update(u, e)
    assert rel_err(StructuredNormOptimalILC(sys, w).update(u, e), dense) < RTOL


def test_third_order_model(plant):
    """Any state dimension: a 3-state model (closed loop × first-order lag)."""
    A = np.zeros((3, 3))
    A[:2, :2] = plant.A
    A[:2, 2:] = plant.B * 0.3
    A[2, 2] = 0.7
    B = np.array([[0.0], [0.0], [1.0]])
    sys = DiscreteSISO(A, B, np.array([[1.0, 0.0, 0.0]]), 0.0, DT)
    n = 50
    rng = np.random.default_rng(8)
    w = weights(n, rng)
    u, e = rng.normal(size=n), rng.normal(size=n)
    ref = NormOptimalILC.from_system(sys, w).update(u, e)
    assert rel_err(StructuredNormOptimalILC(sys, w).update(u, e), ref) < RTOL


def test_full_weight_is_rejected_with_its_name(plant):
    w = ILCWeights.create(4, DT, np.eye(4), 1.0, 0.0)
    with pytest.raises(ValueError, match="W_e is a full matrix"):
        StructuredNormOptimalILC(plant, w)


def test_with_weights_refactors(plant):
    n = 40
    w = ILCWeights.create(n, DT, 1.0, 1e-2, 1e-4)
    rng = np.random.default_rng(9)
    u, e = rng.normal(size=n), rng.normal(size=n)
    fast = StructuredNormOptimalILC(plant, w).with_weights(w.with_du_scale(10.0))
    dense = NormOptimalILC.from_system(plant, w.with_du_scale(10.0))
    assert rel_err(fast.update(u, e), dense.update(u, e)) < RTOL
