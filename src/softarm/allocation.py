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

**Any placement** (:class:`BellowsGeometry`). Bellows i at the angle :math:`\varphi_i` around
the joint axis exerts the torque :math:`\eta p_i c_i` on :math:`(\alpha, \beta)`, with the
lever direction :math:`c_i = (\sin\varphi_i, -\cos\varphi_i)` (:mod:`softarm.arm_spec`). The
decoupled differences are the torque per η,

.. math:: (\Delta p_\alpha, \Delta p_\beta) = C p, \qquad C = [c_A\ c_B\ c_C],

which for the paper's (0°, 120°, 240°) is eq. (7) applied to eq. (1): the levers sum to zero,
so C p depends only on the differences. For another placement Σ c_i ≠ 0: equal pressures twist
the arm, so C p is the only choice for which Δp_α moves α alone *at any p̄*; the pressures are
then **gauge** pressures (the torque is produced by the pressure above ambient). The solutions of
C p = Δp form the line :math:`p^0 + t\,n`, with :math:`p^0 = C^+ \Delta p` and the balance
pattern n (C n = 0, :func:`softarm.arm_spec.balance_weights`). When n > 0, min(p) grows strictly
along the line, so exactly one point has min(p) = p̄ (eqs. 3-5 generalised):

.. math:: p_i = \max_j \left\{ p^0_i + \frac{n_i}{n_j} (\bar p - p^0_j) \right\}.

With n = (1, 1, 1) this is eqs. (3)-(5). n > 0 holds exactly when every gap between
neighbouring bellows is below 180°; otherwise (all three bellows in one half-plane, including
coincident ones) some torques cannot be produced and :class:`BellowsGeometry` refuses the
placement. The paper's placement is evaluated by eqs. (3)-(7) themselves, bit for bit.

All pressures are in bar (for the paper's placement gauge or absolute, as long as they are
consistent; for any other, gauge). Every function accepts scalars or broadcastable arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softarm.arm_spec import (
    PAPER_ANGLES_DEG,
    balance_weights,
    check_bellows_angles,
    lever_directions,
)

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


@dataclass(frozen=True)
class BellowsGeometry:
    """Placement of bellows A, B, C around the joint axis (frozen, validated).

    Parameters
    ----------
    angles_deg : (float, float, float)
        Angles φ_A, φ_B, φ_C [deg] (see :mod:`softarm.arm_spec` for the frame); default the
        paper's (0, 120, 240).

    Raises
    ------
    ValueError
        A degenerate placement (a gap of 180° or more between neighbouring bellows).
    """

    angles_deg: tuple[float, float, float] = PAPER_ANGLES_DEG

    def __post_init__(self) -> None:
        object.__setattr__(self, "angles_deg", check_bellows_angles(self.angles_deg))

    @property
    def is_paper(self) -> bool:
        """True for the paper's (0°, 120°, 240°): ξ is then eqs. (3)-(7) exactly."""
        return self.angles_deg == PAPER_ANGLES_DEG

    @cached_property
    def levers(self) -> Float:
        """C = [c_A c_B c_C], shape (2, 3): torque per η and unit pressure on (α, β)."""
        return lever_directions(self.angles_deg)

    @cached_property
    def balance(self) -> Float:
        """Balance pattern n > 0 with C n = 0, largest entry 1 (ones for the paper)."""
        return balance_weights(self.levers)

    @cached_property
    def pinv(self) -> Float:
        """Pseudo-inverse C⁺, shape (3, 2): the particular solution p⁰ = C⁺ Δp."""
        return np.asarray(np.linalg.pinv(self.levers), dtype=float)


PAPER_GEOMETRY = BellowsGeometry()


def _xi_paper(
    pbar: ArrayLike, dp_alpha: ArrayLike, dp_beta: ArrayLike
) -> tuple[Float, Float, Float]:
    """Eqs. (3)-(5) after inverting eq. (7) (the paper's placement)."""
    p = np.asarray(pbar, dtype=float)
    dp_ab, dp_bc = decoupled_to_differences(dp_alpha, dp_beta)
    zero = np.zeros_like(dp_ab)
    p_a = p + np.maximum(np.maximum(zero, dp_ab), dp_ab + dp_bc)
    p_b = p + np.maximum(np.maximum(zero, dp_bc), -dp_ab)
    p_c = p + np.maximum(np.maximum(zero, -dp_bc), -dp_ab - dp_bc)
    return p_a, p_b, p_c


def _xi_general(
    pbar: ArrayLike, dp_alpha: ArrayLike, dp_beta: ArrayLike, geometry: BellowsGeometry
) -> tuple[Float, Float, Float]:
    """Generalised eqs. (3)-(5): p = p⁰ + n t with t = max_j (p̄ − p⁰_j)/n_j (module docstring).

    The bellows with the largest (p̄ − p⁰_j)/n_j is set to p̄ exactly, so min(p) = p̄ holds to
    the rounding of the others.
    """
    p, a, b = np.broadcast_arrays(
        np.asarray(pbar, dtype=float),
        np.asarray(dp_alpha, dtype=float),
        np.asarray(dp_beta, dtype=float),
    )
    ci, n = geometry.pinv, geometry.balance
    p0 = [ci[i, 0] * a + ci[i, 1] * b for i in range(3)]
    s = [(p - p0[i]) / n[i] for i in range(3)]
    t = np.maximum(np.maximum(s[0], s[1]), s[2])
    out = [np.where(s[i] >= t, p, p0[i] + n[i] * t) for i in range(3)]
    return out[0], out[1], out[2]


def xi(
    pbar: ArrayLike,
    dp_alpha: ArrayLike,
    dp_beta: ArrayLike,
    geometry: BellowsGeometry | None = None,
) -> tuple[Float, Float, Float]:
    """Delta Representation to absolute pressures, ξ(p̄, Δp_α, Δp_β) -> (p_A, p_B, p_C).

    Parameters
    ----------
    pbar : array_like
        Lower pressure bound p̄ [bar]; it equals min(p_A, p_B, p_C) of the result.
    dp_alpha, dp_beta : array_like
        Decoupled pressure differences [bar]: the bellows torque on (α, β) divided by η.
    geometry : BellowsGeometry, optional
        Placement of the bellows; default the paper's (eqs. (3)-(5) after inverting eq. (7)).

    Returns
    -------
    p_a, p_b, p_c : ndarray
        Bellows pressures [bar] (gauge for a placement other than the paper's).
    """
    if geometry is None or geometry.is_paper:
        return _xi_paper(pbar, dp_alpha, dp_beta)
    return _xi_general(pbar, dp_alpha, dp_beta, geometry)


def xi_inverse(
    p_a: ArrayLike, p_b: ArrayLike, p_c: ArrayLike, geometry: BellowsGeometry | None = None
) -> tuple[Float, Float, Float]:
    """Absolute pressures to the Delta Representation, (p_A, p_B, p_C) -> (p̄, Δp_α, Δp_β).

    p̄ = min(p_A, p_B, p_C) [bar]; (Δp_α, Δp_β) = C p, i.e. eqs. (1) and (7) for the paper's
    placement (the default) [bar].
    """
    a = np.asarray(p_a, dtype=float)
    b = np.asarray(p_b, dtype=float)
    c = np.asarray(p_c, dtype=float)
    pbar = np.minimum(np.minimum(a, b), c)
    if geometry is None or geometry.is_paper:
        dp_alpha, dp_beta = differences_to_decoupled(a - b, b - c)
        return pbar, dp_alpha, dp_beta
    lv = geometry.levers
    return (
        pbar,
        lv[0, 0] * a + lv[0, 1] * b + lv[0, 2] * c,
        lv[1, 0] * a + lv[1, 1] * b + lv[1, 2] * c,
    )


def max_pressure(
    pbar: ArrayLike,
    dp_alpha: ArrayLike,
    dp_beta: ArrayLike,
    geometry: BellowsGeometry | None = None,
) -> Float:
    """Largest of the three bellows pressures ξ produces [bar] (for limit checks)."""
    p_a, p_b, p_c = xi(pbar, dp_alpha, dp_beta, geometry)
    return np.maximum(np.maximum(p_a, p_b), p_c)


def amplitude_limit(
    pbar: float,
    direction: tuple[float, float],
    max_pressure_bar: float,
    geometry: BellowsGeometry | None = None,
) -> float:
    """Largest a [bar] with every bellows ≤ ``max_pressure_bar`` for Δp = ±a·``direction``.

    Each p_i(p̄, s·d) is a maximum of affine functions :math:`a_{ij} + b_{ij} s` of s (the
    generalised eqs. 3-5), hence the bound :math:`\\min_{ij} (p_{max} - a_{ij}) / |b_{ij}|`; for
    the paper's placement this is :math:`(p_{max} - \\bar p) / \\max_s \\max_i p_i(0, s d)`.
    Negative when p̄ itself exceeds the limit.
    """
    e = np.asarray(direction, dtype=float)
    if geometry is None or geometry.is_paper:
        c = max(float(max_pressure(0.0, *(sgn * e))) for sgn in (1.0, -1.0))
        return (max_pressure_bar - pbar) / c
    n, p0 = geometry.balance, geometry.pinv @ e
    bound = math.inf
    for i in range(3):
        for j in range(3):
            a_ij = n[i] / n[j] * pbar
            b_ij = abs(float(p0[i] - n[i] / n[j] * p0[j]))
            if b_ij > 1e-12:
                bound = min(bound, (max_pressure_bar - a_ij) / b_ij)
            elif a_ij > max_pressure_bar:
                bound = min(bound, max_pressure_bar - a_ij)
    return float(bound)
