"""Certificate: ρ and σ_max of Q − L P_true, worst case, failure, predicted fixed point."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_cases import DT, N, serial_output

from softarm.ilc import (
    CertificateError,
    ILCWeights,
    NormOptimalILC,
    certify,
    certify_plant,
    closed_loop_example,
    lifted_matrix,
    output_window,
)

W = dict(w_e=1.0, w_du=1e-2, w_udot=1e-5)


def law(plant, n=N):
    solver = NormOptimalILC.from_system(plant, ILCWeights.create(n, DT, **W))
    return solver, *solver.learning_matrices()


def test_rho_and_sigma_match_numpy_on_small_cases():
    rng = np.random.default_rng(0)
    for _ in range(5):
        Q, L, P = (rng.normal(size=(6, 6)) for _ in range(3))
        c = certify_plant(Q, L, P, "rand")
        T = Q - L @ P
        assert c.rho == pytest.approx(max(abs(np.linalg.eigvals(T))), rel=1e-12)
        assert c.sigma_max == pytest.approx(np.linalg.svd(T, compute_uv=False)[0], rel=1e-12)
        E = P @ T @ np.linalg.inv(P)
        assert c.sigma_max_error == pytest.approx(np.linalg.norm(E, 2), rel=1e-8)


def test_exact_model_is_certified_and_sign_flipped_gain_fails(plant):
    _, Q, L = law(plant, 40)
    ok = certify(Q, L, {"nominal": plant})
    assert ok.converges and ok.monotone and ok.sigma_max < 1
    ok.require(monotone=True)
    flipped = certify(Q, L, {"nominal": plant, "flipped": -lifted_matrix(plant, 40)})
    assert flipped.worst.label == "flipped"
    assert flipped.worst.rho > 1 and not flipped.converges
    with pytest.raises(CertificateError, match="flipped"):
        flipped.require()


def lpv_grid():
    """Closed loops over a κη × T grid standing in for the p̄ × mass range and model error."""
    return {
        f"ke={ke},T={T}": closed_loop_example(ke, T, DT)
        for ke in (16.0, 20.0, 24.0)
        for T in (0.016, 0.02, 0.026)
    }


def test_grid_worst_case_and_perturbed_plant_converges_to_prediction(plant, reference):
    solver, Q, L = law(plant)
    cert = certify(Q, L, lpv_grid(), reference=output_window(reference, N))
    assert cert.converges
    assert cert.rho_max == max(p.rho for p in cert.plants)
    assert cert.summary()["worst"] == cert.worst.label

    true = lpv_grid()["ke=24.0,T=0.026"]
    Pt = lifted_matrix(true, N)
    r_out = output_window(reference, N)
    pc = certify_plant(Q, L, Pt, "true", r_out, disturbance=Pt @ reference[:N])
    assert pc.sigma_max < 1, "test premise: the perturbed plant is inside the monotone set"
    u = np.zeros(N)
    d0 = np.linalg.norm(u - pc.u_star)
    e0 = np.linalg.norm(r_out - serial_output(Pt, reference, u))
    for j in range(1, 150):
        u = solver.update(u, r_out - serial_output(Pt, reference, u))
        # Guaranteed bound ‖u^j − u*‖ ≤ σ^j ‖u^0 − u*‖ (+ rounding of u*).
        assert np.linalg.norm(u - pc.u_star) <= pc.sigma_max**j * d0 + 1e-9
        e = r_out - serial_output(Pt, reference, u)
        assert np.linalg.norm(e) <= e0 + np.linalg.norm(pc.e_star)  # bounded
    np.testing.assert_allclose(e, pc.e_star, atol=1e-6 * e0 + pc.sigma_max**149 * d0)


def test_plain_matrices_and_iterables_accepted(plant):
    _, Q, L = law(plant, 20)
    c = certify(Q, L, [plant])
    assert c.plants[0].label == "nominal"
    with pytest.raises(ValueError, match="20×20"):
        certify(Q, L, {"bad": np.eye(3)})
    with pytest.raises(ValueError, match="at least one"):
        certify(Q, L, {})
