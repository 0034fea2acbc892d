"""Weight validation names the offending weight; the derivative operator is the paper's D."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.ilc import ILCWeights, WeightError, difference_operator


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"w_e": -1.0, "w_du": 1.0}, "W_e must be positive semidefinite"),
        ({"w_e": 1.0, "w_du": 0.0}, "W_Δu must be positive definite"),
        ({"w_e": 1.0, "w_du": 1.0, "w_udot": np.r_[1.0, -1e-3, 0, 0, 0]}, "W_u̇ must be positive"),
        ({"w_e": np.ones(4), "w_du": 1.0}, "W_e as a diagonal must have length 5"),
        ({"w_e": 1.0, "w_du": np.ones((5, 4))}, "W_Δu must be a scalar"),
        ({"w_e": 1.0, "w_du": np.triu(np.ones((5, 5)))}, "W_Δu must be symmetric"),
        ({"w_e": np.diag([1.0, 1, 1, 1, -0.1]), "w_du": 1.0}, "W_e must be positive semidefinite"),
        ({"w_e": np.nan, "w_du": 1.0}, "W_e contains non-finite"),
    ],
)
def test_invalid_weights_are_rejected_by_name(kwargs, message):
    with pytest.raises(WeightError, match=message):
        ILCWeights.create(5, 0.02, **kwargs)


def test_full_semidefinite_weight_with_rounding_is_accepted():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(6, 2))
    w = ILCWeights.create(6, 0.02, w_e=X @ X.T, w_du=np.eye(6) * 2.0)  # rank 2, PSD
    assert not w.w_e.is_diagonal and w.w_du.is_diagonal is False
    assert not w.all_diagonal
    assert ILCWeights.create(6, 0.02, 1.0, np.linspace(1, 2, 6), 0.5).all_diagonal


def test_difference_operator_is_forward_difference_over_ts_with_zero_last_row():
    u = np.array([0.0, 1.0, 3.0, 6.0])
    D = difference_operator(4, 0.02)
    np.testing.assert_allclose(D @ u, [50.0, 100.0, 150.0, 0.0])
    np.testing.assert_array_equal(D.toarray()[-1], 0.0)


def test_du_scaling_multiplies_only_w_du():
    w = ILCWeights.create(3, 0.02, 2.0, 0.5, 0.1)
    s = w.with_du_scale(4.0)
    np.testing.assert_array_equal(s.w_du.matrix(), 2.0 * np.eye(3))
    np.testing.assert_array_equal(s.w_e.matrix(), w.w_e.matrix())
    np.testing.assert_array_equal(s.w_udot.matrix(), w.w_udot.matrix())
