"""Lifted model: Markov parameters, the one-sample alignment, interleaving, FFT products."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_cases import DT, N, serial_output

import control
from softarm.ilc import (
    DiscreteSISO,
    closed_loop_example,
    deinterleave,
    input_window,
    interleave,
    interleave_permutation,
    interleaved_lifted,
    lifted_matrix,
    markov_parameters,
    output_window,
    serial_disturbance,
)
from softarm.ilc.lifted import block_diagonal, free_response, toeplitz_matvec, toeplitz_rmatvec


def simulate(sys: DiscreteSISO, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Samples y_0..y_len(u) of x+ = Ax + Bu, y = Cx + Du (last input repeated for y_N)."""
    x = x0.astype(float).copy()
    y = []
    for k in range(u.size + 1):
        uk = u[min(k, u.size - 1)]
        y.append(float(sys.C[0] @ x + sys.D * uk))
        x = sys.A @ x + sys.B[:, 0] * uk
    return np.array(y)


def test_example_plant_matches_python_control_zoh(plant):
    # Independent discretisation by python-control; both are expm-based, so agree to rounding.
    s = control.tf([20.0], [0.02, 1.0, 20.0])
    d = control.sample_system(s, DT, method="zoh")
    num, den = control.tfdata(control.ss2tf(plant.A, plant.B, plant.C, plant.D, DT))
    dn, dd = control.tfdata(d)
    np.testing.assert_allclose(np.trim_zeros(num[0][0]) / den[0][0][0], dn[0][0] / dd[0][0][0])
    np.testing.assert_allclose(den[0][0] / den[0][0][0], dd[0][0] / dd[0][0][0])
    # Unity closed loop: DC gain 1, so the Markov parameters of a long horizon sum to 1.
    assert markov_parameters(plant, 2000).sum() == pytest.approx(1.0, abs=1e-12)


def test_lifted_matrix_reproduces_simulation_with_one_sample_shift(plant):
    rng = np.random.default_rng(1)
    u = rng.normal(size=N)
    x0 = np.array([0.3, -2.0])
    y = simulate(plant, u, x0)
    P = lifted_matrix(plant, N)
    assert P[0, 0] == pytest.approx(float(plant.C[0] @ plant.B[:, 0]))  # diagonal CB
    assert np.all(np.triu(P, 1) == 0.0)
    # Window y_1..y_N = P u + C A^{i+1} x0; y_0 = C x0 is dropped. Rounding of a 139-step
    # recursion with |A| < 1 stays at a few eps of the output scale.
    lhs = output_window(y, N)
    np.testing.assert_allclose(lhs, P @ u + free_response(plant, x0, N), rtol=0, atol=1e-12)
    assert y[0] == pytest.approx(0.3)


def test_serial_error_alignment(plant, P, reference):
    """e = r_1..r_N - y_1..y_N while the loop is driven by r_0..r_{N-1} + u."""
    rng = np.random.default_rng(2)
    u = rng.normal(scale=0.1, size=N)
    y = simulate(plant, np.concatenate([reference[:N] + u]), np.zeros(2))
    e = output_window(reference, N) - output_window(y, N)
    d = serial_disturbance(P, reference)
    np.testing.assert_allclose(e, output_window(reference, N) - P @ u - d, atol=1e-12)
    np.testing.assert_allclose(output_window(y, N), serial_output(P, reference, u), atol=1e-12)


def test_windows_reject_short_sequences():
    with pytest.raises(ValueError, match="need 11 output samples"):
        output_window(np.zeros(10), 10)
    with pytest.raises(ValueError, match="need 10 input samples"):
        input_window(np.zeros(9), 10)


def test_feedthrough_needs_unshifted_lifting():
    sys = DiscreteSISO(np.array([[0.5]]), np.array([[1.0]]), np.array([[2.0]]), 0.7, 0.02)
    with pytest.raises(ValueError, match="shift=0"):
        lifted_matrix(sys, 5)
    P0 = lifted_matrix(sys, 5, shift=0)
    np.testing.assert_allclose(np.diag(P0), 0.7)
    np.testing.assert_allclose(P0[1:, 0], [2.0, 1.0, 0.5, 0.25])
    u = np.arange(5.0)
    np.testing.assert_allclose(simulate(sys, u, np.zeros(1))[:5], P0 @ u, atol=1e-14)


def test_interleaved_form_is_permuted_block_diagonal():
    n = 7
    a = closed_loop_example(20.0, 0.02, DT)
    b = closed_loop_example(12.0, 0.03, DT)
    Pa, Pb = lifted_matrix(a, n), lifted_matrix(b, n)
    p = interleave_permutation(n)
    Pint = interleaved_lifted([a, b], n)
    np.testing.assert_array_equal(Pint, block_diagonal([Pa, Pb])[np.ix_(p, p)])
    va, vb = np.arange(n) + 0.5, -np.arange(n) - 0.25
    v = interleave([va, vb])
    np.testing.assert_array_equal(v, np.concatenate([va, vb])[p])
    np.testing.assert_array_equal(v[:4], [va[0], vb[0], va[1], vb[1]])
    ra, rb = deinterleave(Pint @ v)
    np.testing.assert_allclose(ra, Pa @ va, atol=1e-15)
    np.testing.assert_allclose(rb, Pb @ vb, atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 139, 1000])
def test_fft_toeplitz_products(plant, n):
    rng = np.random.default_rng(n)
    h = markov_parameters(plant, n)
    P = lifted_matrix(plant, n)
    x = rng.normal(size=n)
    # FFT round-off ~ eps·log2(n)·‖h‖₁‖x‖∞ ≲ 1e-13 here.
    np.testing.assert_allclose(toeplitz_matvec(h, x), P @ x, atol=1e-12)
    np.testing.assert_allclose(toeplitz_rmatvec(h, x), P.T @ x, atol=1e-12)
