r"""Gravity feedforward (paper Sec. V-A), for any orientation, and the static pressure of a pose.

Sign convention: a positive Δp_i produces a positive torque on axis i. With the gravity
direction :math:`\hat g` in the arm's base frame (:mod:`softarm.arm_spec`), gravity's torques
are :math:`\tau_{g,i} = (M/2 + m)\, g R_0\, (\partial n/\partial q_i \cdot \hat g)` [N·m] (the
movable link's centre of mass at R0/2, the load at R0). The feedforward cancels them at the set
point:

.. math::

    \Delta p_{i, ff} = -\frac{(M g R_0/2 + m g R_0)\,
        (\partial n/\partial q_i \cdot \hat g)(\alpha_{SP}, \beta_{SP})}{\eta_i(\bar p)}
    \quad [\text{bar}], \qquad i = \alpha, \beta.

For the paper's ``upright`` arm (:math:`\hat g = -e_x`) this is exactly the paper's
:math:`\Delta p_{\beta, ff} = (M g R_0/2 + m g R_0) \cos\beta_{SP} / \eta_\beta` and
:math:`\Delta p_{\alpha, ff} = 0`; ``hanging`` flips its sign; ``lying`` moves it to α
(:math:`\cos\alpha_{SP}\cos\beta_{SP}`). Evaluated at 50 Hz with the controller, on the set point
(without the ILC correction).
"""

from __future__ import annotations

from collections.abc import Sequence

from softarm.arm_spec import UPRIGHT, gravity_torque_factors
from softarm.control.feedback import LPVModelLike, Pair, clip_pbar


def gravity_torque_amplitude(model: LPVModelLike, mass_kg: float) -> float:
    """(M/2 + m) g R0 [N·m]: the largest gravity torque (on β at β = 0 when upright)."""
    return (model.link_mass_kg / 2.0 + mass_kg) * model.gravity_m_s2 * model.radius_m


def feedforward_pair(
    model: LPVModelLike,
    beta_sp_rad: float,
    pbar_bar: float,
    mass_kg: float,
    *,
    alpha_sp_rad: float = 0.0,
    gravity_dir: Sequence[float] = UPRIGHT,
) -> Pair:
    """(Δp_α,ff, Δp_β,ff) [bar] that cancel gravity at the set point (α_SP, β_SP) [rad].

    Parameters
    ----------
    model : LPVModelLike
        Identified model (η_i(p̄), M, R0, g).
    beta_sp_rad : float
        Set point of β [rad].
    pbar_bar : float
        Stiffness level p̄ [bar], used for η_i(p̄) (clipped to the model's range, as in the
        controller).
    mass_kg : float
        Load mass the controller assumes [kg].
    alpha_sp_rad : float
        Set point of α [rad] (no effect for ``upright`` and ``hanging``).
    gravity_dir : sequence of 3 floats
        Unit gravity direction in the base frame (:func:`softarm.arm_spec.gravity_direction`);
        default the paper's ``upright``.
    """
    f_alpha, f_beta = gravity_torque_factors(alpha_sp_rad, beta_sp_rad, gravity_dir)
    amp = gravity_torque_amplitude(model, mass_kg)
    pb = clip_pbar(model, pbar_bar)
    ff_beta = amp * -f_beta / model.axis_params("beta", pb).eta
    if f_alpha == 0.0:
        return 0.0, ff_beta
    return amp * -f_alpha / model.axis_params("alpha", pb).eta, ff_beta


def gravity_feedforward(
    model: LPVModelLike, beta_sp_rad: float, pbar_bar: float, mass_kg: float
) -> float:
    """Δp_β,ff [bar] of the paper's upright arm at the set point β_SP [rad] (see
    :func:`feedforward_pair` for any orientation)."""
    return feedforward_pair(model, beta_sp_rad, pbar_bar, mass_kg)[1]


def static_hold_dp(
    model: LPVModelLike,
    alpha_rad: float,
    beta_rad: float,
    pbar_bar: float,
    mass_kg: float,
    *,
    gravity_dir: Sequence[float] = UPRIGHT,
) -> Pair:
    """Static (Δp_α, Δp_β) [bar] that holds the pose (α, β) on the linear model plus gravity.

    :math:`\\Delta p_i = k_i q_i / \\eta_i + \\Delta p_{i, ff}(\\alpha, \\beta)`. At steady
    state the controller's integrator supplies the stiffness part, the feedforward the gravity
    part.
    """
    pa = model.axis_params("alpha", clip_pbar(model, pbar_bar))
    pb = model.axis_params("beta", clip_pbar(model, pbar_bar))
    ff = feedforward_pair(
        model, beta_rad, pbar_bar, mass_kg, alpha_sp_rad=alpha_rad, gravity_dir=gravity_dir
    )
    return pa.k * alpha_rad / pa.eta + ff[0], pb.k * beta_rad / pb.eta + ff[1]
