"""Valve flow and chamber filling against closed forms (ISO 6358, Richer & Hurmuzlu)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from softarm.twin.packing import R_AIR, RHO0, T0
from softarm.twin.pneumatics import chamber_rate, flow_phi, mass_flow, spool_opening

C = 1e-8  # 1 dm³/(s·bar) in m³/(s·Pa)
B = 0.35
XL = 0.995
TEMP = 293.15
V = 3e-4


def test_flow_function_regions() -> None:
    assert flow_phi(0.2, B, XL) == 1.0  # choked
    x = 0.6
    assert flow_phi(x, B, XL) == pytest.approx(math.sqrt(1 - ((x - B) / (1 - B)) ** 2))
    # continuous at the laminar boundary and zero at equal pressures
    assert flow_phi(XL - 1e-12, B, XL) == pytest.approx(flow_phi(XL, B, XL), rel=1e-6)
    assert flow_phi(1.0, B, XL) == 0.0


def test_mass_flow_choked_value_and_reversal() -> None:
    p_up = 6e5
    expected = C * RHO0 * p_up * math.sqrt(T0 / TEMP)
    assert mass_flow(C, p_up, 1e5, TEMP, B, XL) == pytest.approx(expected, rel=1e-14)
    assert mass_flow(C, 1e5, p_up, TEMP, B, XL) == pytest.approx(-expected, rel=1e-14)


def test_choked_charging_is_a_linear_ramp() -> None:
    """Choked inflow from a constant supply: dp/dt = k R T C ρ0 p_s sqrt(T0/T) / V (constant)."""
    p_s, k_in = 6e5, 1.4
    rate = k_in * R_AIR * TEMP * C * RHO0 * p_s * math.sqrt(T0 / TEMP) / V

    def f(t: float, y: np.ndarray) -> list[float]:
        m = mass_flow(C, p_s, y[0], TEMP, B, XL)
        return [chamber_rate(y[0], V, 0.0, m, 0.0, TEMP, k_in, 1.0, 1.2)]

    # choked while p / p_s <= b: from 1 bar abs up to 2.1 bar abs
    t_end = (B * p_s - 1e5) / rate * 0.99
    sol = solve_ivp(f, (0, t_end), [1e5], rtol=1e-10, atol=1e-6, dense_output=True)
    t = np.linspace(0, t_end, 20)
    np.testing.assert_allclose(sol.sol(t)[0], 1e5 + rate * t, rtol=1e-8)


def test_isothermal_choked_exhaust_is_exponential() -> None:
    """Choked outflow (p_atm / p <= b) with k_out = 1: p(t) = p0 exp(-t/τ),
    τ = V / (R T C ρ0 sqrt(T0/T))."""
    p_atm = 1.01325e5
    tau = V / (R_AIR * TEMP * C * RHO0 * math.sqrt(T0 / TEMP))

    def f(t: float, y: np.ndarray) -> list[float]:
        m = mass_flow(C, y[0], p_atm, TEMP, B, XL)
        return [chamber_rate(y[0], V, 0.0, 0.0, m, TEMP, 1.4, 1.0, 1.2)]

    p0 = 6e5
    t_end = tau * math.log(p0 / (p_atm / B)) * 0.99  # stays choked
    sol = solve_ivp(f, (0, t_end), [p0], rtol=1e-10, atol=1e-6, dense_output=True)
    t = np.linspace(0, t_end, 20)
    np.testing.assert_allclose(sol.sol(t)[0], p0 * np.exp(-t / tau), rtol=1e-8)


def test_volume_term_is_polytropic_compression() -> None:
    """No flow: dp/dt = -k p V̇ / V, i.e. p V^k constant."""
    k = 1.2

    def f(t: float, y: np.ndarray) -> list[float]:
        vol = V * (1 + 0.3 * t)
        return [chamber_rate(y[0], vol, 0.3 * V, 0.0, 0.0, TEMP, 1.4, 1.0, k)]

    sol = solve_ivp(f, (0, 1.0), [2e5], rtol=1e-11, atol=1e-6)
    assert sol.y[0, -1] == pytest.approx(2e5 * (1 / 1.3) ** k, rel=1e-8)


def test_spool_deadband() -> None:
    assert spool_opening(0.005, 0.01) == 0.0
    assert spool_opening(1.0, 0.01) == 1.0
    assert spool_opening(-0.505, 0.01) == pytest.approx(-0.5)
