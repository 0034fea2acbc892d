"""Per-axis parameters of the paper's third-order model.

The model of one axis ``i`` (paper eq. (13)) is

.. math::

    G_i(s, \\bar p, m) = \\frac{\\eta_i}{T_i s + 1}\\,
        \\frac{1}{(m + M/4) R_0^2 s^2 + d_i s + k_i}

from the decoupled pressure difference :math:`\\Delta p_i` [bar] to the angle [rad].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Axis = Literal["alpha", "beta"]
AXES: tuple[Axis, Axis] = ("alpha", "beta")


@dataclass(frozen=True)
class AxisParams:
    """Parameters of one axis at one stiffness level p̄.

    Attributes
    ----------
    eta : float
        Static pressure-to-torque gain η [N·m/bar].
    T : float
        Time constant of the driving-torque lag [s].
    d : float
        Viscous damping [N·m·s/rad].
    k : float
        Joint stiffness [N·m/rad].
    """

    eta: float
    T: float
    d: float
    k: float


def inertia(mass_kg: float, link_mass_kg: float, radius_m: float) -> float:
    """Inertia J = (m + M/4) R0² [kg·m²] of the paper's linearised pendulum (eq. (11))."""
    return (mass_kg + link_mass_kg / 4.0) * radius_m**2
