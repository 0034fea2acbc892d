r"""Delta Representation: the control allocation of the paper (Sec. III).

The three bellows pressures :math:`(p_A, p_B, p_C)` are represented by the lower pressure bound
:math:`\bar p` (related to the joint stiffness) and two decoupled pressure differences
:math:`(\Delta p_\alpha, \Delta p_\beta)` aligned with the angles :math:`(\alpha, \beta)`.

Pressure differences (eq. 1):

.. math:: \Delta p_{AB} = p_A - p_B, \qquad \Delta p_{BC} = p_B - p_C

Decoupled differences (eq. 7):

.. math::

    \begin{bmatrix}\Delta p_\alpha \\ \Delta p_\beta\end{bmatrix} =
    \begin{bmatrix}0 & \sqrt3/2 \\ -1 & -1/2\end{bmatrix}
    \begin{bmatrix}\Delta p_{AB} \\ \Delta p_{BC}\end{bmatrix}

Absolute pressures under :math:`\bar p = \min(p_A, p_B, p_C)` (eqs. 3-5):

.. math::

    p_A &= \max\{\bar p,\ \bar p + \Delta p_{AB},\ \bar p + \Delta p_{AB} + \Delta p_{BC}\} \\
    p_B &= \max\{\bar p,\ \bar p + \Delta p_{BC},\ \bar p - \Delta p_{AB}\} \\
    p_C &= \max\{\bar p,\ \bar p - \Delta p_{BC},\ \bar p - \Delta p_{AB} - \Delta p_{BC}\}

The composition is the bijection :math:`\xi` (eq. 8); :func:`xi_inverse` is its inverse.
All pressures are in bar (gauge or absolute, as long as they are consistent). Every function
accepts scalars or broadcastable arrays.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

SQRT3 = float(np.sqrt(3.0))

#: Linear map (eq. 7) from (Δp_AB, Δp_BC) to (Δp_α, Δp_β).
T_DECOUPLE = np.array([[0.0, SQRT3 / 2.0], [-1.0, -0.5]])
#: Its inverse, from (Δp_α, Δp_β) to (Δp_AB, Δp_BC).
T_DECOUPLE_INV = np.linalg.inv(T_DECOUPLE)

Float = NDArray[np.float64]


def decoupled_to_differences(dp_alpha: ArrayLike, dp_beta: ArrayLike) -> tuple[Float, Float]:
    """Invert eq. (7): Δp_BC = 2Δp_α/√3, Δp_AB = −Δp_β − Δp_α/√3 [bar]."""
    a = np.asarray(dp_alpha, dtype=float)
    b = np.asarray(dp_beta, dtype=float)
    dp_bc = 2.0 * a / SQRT3
    dp_ab = -b - a / SQRT3
    return dp_ab, dp_bc


def differences_to_decoupled(dp_ab: ArrayLike, dp_bc: ArrayLike) -> tuple[Float, Float]:
    """Eq. (7): Δp_α = (√3/2) Δp_BC, Δp_β = −Δp_AB − Δp_BC/2 [bar]."""
    ab = np.asarray(dp_ab, dtype=float)
    bc = np.asarray(dp_bc, dtype=float)
    return SQRT3 / 2.0 * bc, -ab - 0.5 * bc


def xi(pbar: ArrayLike, dp_alpha: ArrayLike, dp_beta: ArrayLike) -> tuple[Float, Float, Float]:
    """Delta Representation to absolute pressures, ξ(p̄, Δp_α, Δp_β) -> (p_A, p_B, p_C).

    Parameters
    ----------
    pbar : array_like
        Lower pressure bound p̄ [bar]; it equals min(p_A, p_B, p_C) of the result.
    dp_alpha, dp_beta : array_like
        Decoupled pressure differences [bar].

    Returns
    -------
    p_a, p_b, p_c : ndarray
        Bellows pressures [bar], eqs. (3)-(5) after inverting eq. (7).
    """
    p = np.asarray(pbar, dtype=float)
    dp_ab, dp_bc = decoupled_to_differences(dp_alpha, dp_beta)
    zero = np.zeros_like(dp_ab)
    p_a = p + np.maximum(np.maximum(zero, dp_ab), dp_ab + dp_bc)
    p_b = p + np.maximum(np.maximum(zero, dp_bc), -dp_ab)
    p_c = p + np.maximum(np.maximum(zero, -dp_bc), -dp_ab - dp_bc)
    return p_a, p_b, p_c


def xi_inverse(p_a: ArrayLike, p_b: ArrayLike, p_c: ArrayLike) -> tuple[Float, Float, Float]:
    """Absolute pressures to the Delta Representation, (p_A, p_B, p_C) -> (p̄, Δp_α, Δp_β).

    p̄ = min(p_A, p_B, p_C); the differences follow eqs. (1) and (7) [bar].
    """
    a = np.asarray(p_a, dtype=float)
    b = np.asarray(p_b, dtype=float)
    c = np.asarray(p_c, dtype=float)
    pbar = np.minimum(np.minimum(a, b), c)
    dp_alpha, dp_beta = differences_to_decoupled(a - b, b - c)
    return pbar, dp_alpha, dp_beta


def max_pressure(pbar: ArrayLike, dp_alpha: ArrayLike, dp_beta: ArrayLike) -> Float:
    """Largest of the three bellows pressures ξ produces [bar] (for limit checks)."""
    p_a, p_b, p_c = xi(pbar, dp_alpha, dp_beta)
    return np.maximum(np.maximum(p_a, p_b), p_c)
