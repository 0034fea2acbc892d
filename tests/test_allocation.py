"""Delta Representation ξ (paper eqs. 1-8): properties on random inputs."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.allocation import (
    T_DECOUPLE,
    decoupled_to_differences,
    max_pressure,
    xi,
    xi_inverse,
)

pressure = st.floats(min_value=0.0, max_value=6.0, allow_nan=False)
delta = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)
# Tolerance: the map is piecewise linear with O(1) coefficients, so round-off is a few ulps of
# the largest operand (<= ~10 bar): 1e-12 bar leaves three orders of magnitude of margin.
TOL = 1e-12


@settings(max_examples=500)
@given(pressure, delta, delta)
def test_round_trip_from_delta(pbar: float, dpa: float, dpb: float) -> None:
    p = xi(pbar, dpa, dpb)
    back = xi_inverse(*p)
    np.testing.assert_allclose(back, (pbar, dpa, dpb), atol=TOL)


@settings(max_examples=500)
@given(pressure, pressure, pressure)
def test_round_trip_from_pressures(pa: float, pb: float, pc: float) -> None:
    """ξ ∘ ξ⁻¹ = id on the whole pressure space: ξ is onto, hence (with the other round
    trip) a bijection."""
    np.testing.assert_allclose(xi(*xi_inverse(pa, pb, pc)), (pa, pb, pc), atol=TOL)


@settings(max_examples=500)
@given(pressure, delta, delta)
def test_min_constraint_and_differences(pbar: float, dpa: float, dpb: float) -> None:
    pa, pb, pc = (float(v) for v in xi(pbar, dpa, dpb))
    assert abs(min(pa, pb, pc) - pbar) <= TOL
    assert min(pa, pb, pc) >= pbar - TOL
    dp_ab, dp_bc = decoupled_to_differences(dpa, dpb)
    assert abs((pa - pb) - float(dp_ab)) <= TOL
    assert abs((pb - pc) - float(dp_bc)) <= TOL
    # eq. (7) reproduces the decoupled differences from the absolute pressures
    np.testing.assert_allclose(T_DECOUPLE @ [pa - pb, pb - pc], [dpa, dpb], atol=TOL)


@settings(max_examples=300)
@given(pressure, delta, delta, delta, delta)
def test_injective(pbar: float, a1: float, b1: float, a2: float, b2: float) -> None:
    """Different Delta points never map to the same pressures."""
    p1 = np.array(xi(pbar, a1, b1))
    p2 = np.array(xi(pbar, a2, b2))
    if abs(a1 - a2) > 1e-9 or abs(b1 - b2) > 1e-9:
        assert np.max(np.abs(p1 - p2)) > 1e-10


def test_paper_kinematics_directions() -> None:
    """Δp_α acts on B against C; Δp_β on B and C against A (paper eqs. 6-7)."""
    pa, pb, pc = (float(v) for v in xi(1.0, 0.5, 0.0))
    assert pa == 1.0 + 0.5 / np.sqrt(3) and pb > pc == 1.0
    assert np.isclose(np.sqrt(3) / 2 * (pb - pc), 0.5)
    pa, pb, pc = (float(v) for v in xi(1.0, 0.0, 0.5))
    assert pa == 1.0 and np.isclose(pb, 1.5) and np.isclose(pc, 1.5)
    pa, pb, pc = (float(v) for v in xi(1.0, 0.0, -0.5))
    assert np.isclose(pa, 1.5) and pb == pc == 1.0


def test_vectorised_and_max_pressure() -> None:
    rng = np.random.default_rng(0)
    pbar = rng.uniform(1.0, 1.2, 100)
    dpa, dpb = rng.uniform(-1, 1, (2, 100))
    pa, pb, pc = xi(pbar, dpa, dpb)
    assert pa.shape == (100,)
    np.testing.assert_array_equal(max_pressure(pbar, dpa, dpb), np.maximum(np.maximum(pa, pb), pc))
