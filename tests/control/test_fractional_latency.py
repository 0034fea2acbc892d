"""Fractional measurement latency, discretised exactly, and the certificate's latency set."""

from __future__ import annotations

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.config import Learning
from softarm.control.closed_loop import plant_matrices, plant_with_delay, realised_closed_loop, zoh
from softarm.control.feedback import FeedbackConfig
from softarm.tasks.learning import certificate_delays

MODEL = StandInModel()
DT = 0.02


def _outputs(A: np.ndarray, B: np.ndarray, C: np.ndarray, u: np.ndarray) -> np.ndarray:
    x, y = np.zeros(A.shape[0]), np.empty(u.size)
    for k, uk in enumerate(u):
        y[k] = float(C[0] @ x)
        x = A @ x + B[:, 0] * uk
    return y


@pytest.mark.parametrize("frac", [0.005, 0.0137])
def test_fractional_delay_samples_the_angle_earlier(frac: float) -> None:
    # independent check: the continuous plant under the same held inputs, evaluated at
    # t_k − frac by propagating the state from t_{k-1} over dt − frac (exact ZOH pieces)
    rng = np.random.default_rng(3)
    u = rng.normal(0.0, 0.3, 60)
    Ac, Bc, Cc = plant_matrices(MODEL, "beta", 1.1, 0.2)
    Phi, Gam = zoh(Ac, Bc, DT)
    Phi_f, Gam_f = zoh(Ac, Bc, DT - frac)
    x, truth = np.zeros(3), np.zeros(u.size)
    for k in range(1, u.size):
        truth[k] = float(Cc[0] @ (Phi_f @ x + Gam_f[:, 0] * u[k - 1]))
        x = Phi @ x + Gam[:, 0] * u[k - 1]
    y = _outputs(*plant_with_delay(MODEL, "beta", 1.1, 0.2, DT, 0, frac), u)
    np.testing.assert_allclose(y, truth, rtol=1e-9, atol=1e-12)
    y2 = _outputs(*plant_with_delay(MODEL, "beta", 1.1, 0.2, DT, 2, frac), u)
    np.testing.assert_allclose(y2[2:], y[:-2], rtol=1e-9, atol=1e-12)  # + two whole samples


def test_fraction_interpolates_between_whole_samples() -> None:
    fb = FeedbackConfig()
    h = {
        name: realised_closed_loop(MODEL, fb, "alpha", None, 0.0, d, fraction_s=f).markov(80)
        for name, (d, f) in {
            "0": (0, 0.0),
            "1": (1, 0.0),
            "eps": (0, 1e-9),
            "dt-": (0, DT - 1e-9),
            "5ms": (0, 0.005),
        }.items()
    }
    np.testing.assert_allclose(h["eps"], h["0"], atol=1e-8)
    np.testing.assert_allclose(h["dt-"], h["1"], atol=1e-8)
    # 5 ms is neither (the certificate's old whole sample over-states it by 4×)
    assert np.abs(h["5ms"] - h["0"]).max() < np.abs(h["1"] - h["0"]).max()
    assert np.abs(h["5ms"] - h["0"]).max() > 1e-4
    with pytest.raises(ValueError, match="fraction_s"):
        plant_with_delay(MODEL, "alpha", 1.1, 0.0, DT, 0, DT)


def test_certificate_delay_sets() -> None:
    fb = FeedbackConfig(measurement_delay_s=0.005)
    whole = Learning(certificate_latency="whole_sample")
    frac = Learning(certificate_latency="fractional")
    assert certificate_delays(MODEL, fb, whole) == [(0, 0.0), (1, 0.0)]
    got = certificate_delays(MODEL, fb, frac)
    assert [d for d, _ in got] == [0, 0, 0]
    np.testing.assert_allclose([f for _, f in got], [0.0, 0.005, 0.010], atol=1e-15)
    # a latency of one whole sample lands on the whole-sample grid, not at a fraction ≈ dt
    got = certificate_delays(MODEL, FeedbackConfig(measurement_delay_s=DT), frac)
    assert got == [(0, 0.0), (1, 0.0), (2, 0.0)]
