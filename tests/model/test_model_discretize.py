"""Exact ZOH discretisation against scipy and python-control."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

import control
from softarm.model.discretize import discrete_frf, zoh
from softarm.model.params import AxisParams
from softarm.sysid import lti


def _systems() -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    out = [lti.state_space(AxisParams(eta=0.4, T=0.02, d=0.05, k=3.0), 0.012)]
    # An integrator (singular A) and a random stable 4-state, 2-input system.
    out.append((np.array([[0.0]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.0]])))
    a = rng.standard_normal((4, 4)) - 3 * np.eye(4)
    out.append((a, rng.standard_normal((4, 2)), rng.standard_normal((1, 4)), np.zeros((1, 2))))
    return out


@pytest.mark.parametrize("dt", [1e-3, 0.02, 0.3])
def test_zoh_matches_scipy_and_control(dt: float) -> None:
    for a, b, c, d in _systems():
        ad, bd, cd, dd = zoh(a, b, c, d, dt)
        sa, sb, sc, sd, _ = cont2discrete((a, b, c, d), dt, method="zoh")
        # Both compute the same augmented matrix exponential: agreement to round-off.
        np.testing.assert_allclose(ad, sa, rtol=0, atol=1e-12)
        np.testing.assert_allclose(bd, sb, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(cd, sc)
        np.testing.assert_array_equal(dd, sd)
        sysd = control.sample_system(control.ss(a, b, c, d), dt, method="zoh")
        np.testing.assert_allclose(ad, sysd.A, rtol=0, atol=1e-12)
        np.testing.assert_allclose(bd, sysd.B, rtol=0, atol=1e-12)


def test_discrete_frf_matches_control_and_tends_to_continuous() -> None:
    a, b, c, d = _systems()[0]
    dt = 0.001
    f = np.array([0.1, 1.0, 10.0])
    g = discrete_frf(*zoh(a, b, c, d, dt), f, dt)
    sysd = control.sample_system(control.ss(a, b, c, d), dt, method="zoh")
    ref = np.array([complex(sysd(np.exp(2j * np.pi * fk * dt))) for fk in f])
    np.testing.assert_allclose(g, ref, rtol=1e-10)
    gc = np.array([complex(control.ss(a, b, c, d)(2j * np.pi * fk)) for fk in f])
    # ZOH adds about half a sample of delay: |G_d / G_c - 1| ~ w dt / 2 (plus aliasing).
    np.testing.assert_allclose(np.abs(g / gc - 1), np.pi * f * dt, rtol=0.02)


def test_bad_dt_and_shapes_are_refused() -> None:
    a, b, c, d = _systems()[0]
    with pytest.raises(ValueError, match="dt"):
        zoh(a, b, c, d, 0.0)
    with pytest.raises(ValueError, match="shapes"):
        zoh(a, b[:2], c, d, 0.1)
