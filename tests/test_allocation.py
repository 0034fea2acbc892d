"""Delta Representation ξ (paper eqs. 1-8): properties on random inputs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.allocation import (
    PAPER_GEOMETRY,
    SQRT3,
    T_DECOUPLE,
    BellowsGeometry,
    _xi_general,
    amplitude_limit,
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


# --- any placement (BellowsGeometry) ------------------------------------------------------------


@st.composite
def geometries(draw: st.DrawFn) -> BellowsGeometry:
    """Random valid placements: every gap between neighbours in [10°, 170°], any rotation."""
    g1 = draw(st.floats(20.0, 170.0))
    g2 = draw(st.floats(max(10.0, 190.0 - g1), 170.0))  # third gap 360 - g1 - g2 <= 170
    phi0 = draw(st.floats(-360.0, 360.0))
    angles = [phi0, phi0 + g1, phi0 + g1 + g2]
    order = draw(st.permutations([0, 1, 2]))
    return BellowsGeometry(tuple(angles[i] for i in order))  # type: ignore[arg-type]


# The general map solves 2x2 systems with the pseudo-inverse of C; gaps in [10°, 170°] keep its
# condition number below ~1/sin(10°) ≈ 6, so round-off stays below 1e-13 bar for |p| <= 10 bar:
# 1e-10 leaves three orders of magnitude.
GTOL = 1e-10


@settings(max_examples=300)
@given(geometries(), pressure, delta, delta)
def test_any_geometry_round_trip_and_min(
    g: BellowsGeometry, pbar: float, dpa: float, dpb: float
) -> None:
    p = xi(pbar, dpa, dpb, geometry=g)
    assert abs(min(float(v) for v in p) - pbar) <= GTOL
    np.testing.assert_allclose(xi_inverse(*p, geometry=g), (pbar, dpa, dpb), atol=GTOL)
    # the decoupled differences are the bellows torque per η: C p
    np.testing.assert_allclose(g.levers @ np.array(p, dtype=float), [dpa, dpb], atol=GTOL)


@settings(max_examples=300)
@given(geometries(), pressure, pressure, pressure)
def test_any_geometry_onto(g: BellowsGeometry, pa: float, pb: float, pc: float) -> None:
    """ξ ∘ ξ⁻¹ = id on the whole pressure space: with the other round trip, a bijection."""
    back = xi(*xi_inverse(pa, pb, pc, geometry=g), geometry=g)
    np.testing.assert_allclose(back, (pa, pb, pc), atol=GTOL)


@settings(max_examples=200)
@given(geometries(), pressure, delta, delta)
def test_any_geometry_pbar_adds_no_torque(
    g: BellowsGeometry, pbar: float, dpa: float, dpb: float
) -> None:
    """Raising p̄ at fixed (Δp_α, Δp_β) moves the pressures along the balance pattern only."""
    p1 = np.array(xi(pbar, dpa, dpb, geometry=g), dtype=float)
    p2 = np.array(xi(pbar + 0.5, dpa, dpb, geometry=g), dtype=float)
    np.testing.assert_allclose(g.levers @ (p2 - p1), [0.0, 0.0], atol=GTOL)


@settings(max_examples=300)
@given(pressure, delta, delta)
def test_general_formula_reproduces_the_paper(pbar: float, dpa: float, dpb: float) -> None:
    """The generalised eqs. (3)-(5) at (0°, 120°, 240°) are the paper's eqs. (3)-(7)."""
    general = _xi_general(pbar, dpa, dpb, PAPER_GEOMETRY)
    np.testing.assert_allclose(general, xi(pbar, dpa, dpb), atol=TOL)
    assert PAPER_GEOMETRY.is_paper and np.array_equal(PAPER_GEOMETRY.balance, np.ones(3))
    np.testing.assert_array_equal(
        PAPER_GEOMETRY.levers, [[0.0, SQRT3 / 2, -SQRT3 / 2], [-1.0, 0.5, 0.5]]
    )


def test_default_geometry_is_bit_for_bit_the_paper() -> None:
    rng = np.random.default_rng(3)
    pbar, dpa, dpb = rng.uniform(0, 1.5, 200), *rng.uniform(-1, 1, (2, 200))
    for a, b in zip(
        xi(pbar, dpa, dpb), xi(pbar, dpa, dpb, geometry=BellowsGeometry()), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(
        xi_inverse(pbar, dpa, dpb), xi_inverse(pbar, dpa, dpb, geometry=PAPER_GEOMETRY)
    )


@pytest.mark.parametrize(
    "angles",
    [(0, 90, 180), (0, 10, 20), (0, 0, 200), (0, 120, 120), (30, 30, 30), (0, 100, 280)],
)
def test_degenerate_placements_refused(angles: tuple[float, float, float]) -> None:
    with pytest.raises(ValueError, match=r"degenerate.*half-plane"):
        BellowsGeometry(angles)  # type: ignore[arg-type]


def test_bad_angles_refused() -> None:
    with pytest.raises(ValueError, match="three finite"):
        BellowsGeometry((0.0, 120.0, float("nan")))
    with pytest.raises(ValueError, match="three finite"):
        BellowsGeometry((0.0, 120.0))  # type: ignore[arg-type]


@settings(max_examples=200)
@given(geometries(), st.floats(0.0, 2.0), st.sampled_from([(1.0, 0.0), (0.0, 1.0)]))
def test_amplitude_limit_is_tight(
    g: BellowsGeometry, pbar: float, direction: tuple[float, float]
) -> None:
    """At ±a the highest bellows reaches the limit (and never exceeds it)."""
    p_max = 2.9
    a = amplitude_limit(pbar, direction, p_max, g)
    if a <= 0:
        assert max(float(v) for v in xi(pbar, 0.0, 0.0, g)) >= p_max - GTOL
        return
    peaks = [float(max_pressure(pbar, *(s * a * np.array(direction)), g)) for s in (1.0, -1.0)]
    assert max(peaks) == pytest.approx(p_max, abs=GTOL)


def test_amplitude_limit_paper_path_unchanged() -> None:
    """The paper's placement keeps the closed form (p_max − p̄)/c of the identification."""
    c = max(float(max_pressure(0.0, s, 0.0)) for s in (1.0, -1.0))
    assert amplitude_limit(1.1, (1.0, 0.0), 2.9) == (2.9 - 1.1) / c
    general = amplitude_limit(1.1, (1.0, 0.0), 2.9, BellowsGeometry((0.0, 120.0, 240.0 + 1e-9)))
    assert general == pytest.approx((2.9 - 1.1) / c, rel=1e-8)
