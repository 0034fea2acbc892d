"""Valve mass flow and chamber pressure dynamics (compiled).

Valve flow, ISO 6358 form with sonic conductance C [m³/(s·Pa)] and critical ratio b:

.. math::

    \\dot m = C \\rho_0 p_{up} \\sqrt{T_0/T}\\,\\varphi(p_{dn}/p_{up}),\\quad
    \\varphi(x) = \\begin{cases} 1 & x \\le b \\ (\\text{choked})\\\\
    \\sqrt{1 - \\bigl(\\tfrac{x - b}{1 - b}\\bigr)^2} & b < x < x_\\ell \\ (\\text{subsonic})\\\\
    \\varphi(x_\\ell)\\,\\tfrac{1 - x}{1 - x_\\ell} & x \\ge x_\\ell \\ (\\text{laminar})
    \\end{cases}

The laminar branch near x = 1 removes the infinite slope of the subsonic ellipse (ISO 6358-2013
adds the same region). Flow reverses sign when the downstream pressure is the higher one.

Chamber energy balance (Richer & Hurmuzlu, ASME JDSMC 2000), absolute pressure p, volume V:

.. math::

    \\dot p = \\frac{R T}{V}(k_{in}\\dot m_{in} - k_{out}\\dot m_{out})
        - k_V \\frac{p}{V}\\dot V
"""

from __future__ import annotations

import math

import numba as nb

from softarm.twin.packing import R_AIR, RHO0, T0


@nb.njit(cache=True, error_model="numpy")
def laminar_slope(b: float, x_lam: float) -> float:
    """Slope φ(x_ℓ)/(1 − x_ℓ) of the laminar end region [-]."""
    r = (x_lam - b) / (1.0 - b)
    return math.sqrt(max(0.0, 1.0 - r * r)) / (1.0 - x_lam)


@nb.njit(cache=True, error_model="numpy")
def flow_phi_k(x: float, b: float, inv_1mb: float, x_lam: float, lam_slope: float) -> float:
    """φ(x) with the constants 1/(1 − b) and :func:`laminar_slope` precomputed (hot path)."""
    if x <= b:
        return 1.0
    if x < x_lam:
        r = (x - b) * inv_1mb
        return math.sqrt(max(0.0, 1.0 - r * r))
    return lam_slope * max(0.0, 1.0 - x)


@nb.njit(cache=True, error_model="numpy")
def flow_phi(x: float, b: float, x_lam: float) -> float:
    """Flow function φ(p_down/p_up) of ISO 6358 with a laminar end region."""
    return flow_phi_k(x, b, 1.0 / (1.0 - b), x_lam, laminar_slope(b, x_lam))


@nb.njit(cache=True, error_model="numpy")
def mass_flow_k(
    c_eff: float, p1: float, p2: float, b: float, inv_1mb: float, x_lam: float, lam_slope: float
) -> float:
    """Signed mass flow [kg/s] for c_eff = C ρ0 √(T0/T) [kg/(s·Pa)] (hot path)."""
    if c_eff <= 0.0:
        return 0.0
    if p1 >= p2:
        return c_eff * p1 * flow_phi_k(p2 / p1, b, inv_1mb, x_lam, lam_slope)
    return -c_eff * p2 * flow_phi_k(p1 / p2, b, inv_1mb, x_lam, lam_slope)


@nb.njit(cache=True, error_model="numpy")
def mass_flow(c: float, p1: float, p2: float, temp: float, b: float, x_lam: float) -> float:
    """Signed mass flow from port 1 to port 2 [kg/s] through conductance c [m³/(s·Pa)]."""
    c_eff = c * RHO0 * math.sqrt(T0 / temp)
    return mass_flow_k(c_eff, p1, p2, b, 1.0 / (1.0 - b), x_lam, laminar_slope(b, x_lam))


@nb.njit(cache=True, error_model="numpy")
def chamber_rate(
    p: float,
    vol: float,
    dvol: float,
    m_in: float,
    m_out: float,
    temp: float,
    k_in: float,
    k_out: float,
    k_vol: float,
) -> float:
    """dp/dt of one chamber [Pa/s]; m_in from supply, m_out to exhaust (either may be < 0)."""
    net = 0.0
    net += k_in * m_in if m_in >= 0.0 else k_out * m_in
    net -= k_out * m_out if m_out >= 0.0 else k_in * m_out
    return (R_AIR * temp * net - k_vol * p * dvol) / vol


@nb.njit(cache=True, error_model="numpy")
def spool_opening(x: float, deadband: float) -> float:
    """Signed effective opening of the proportional valve after the deadband, in [-1, 1]."""
    ax = abs(x)
    if ax <= deadband:
        return 0.0
    o = (ax - deadband) / (1.0 - deadband)
    return o if x > 0.0 else -o
