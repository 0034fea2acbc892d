"""Gravity feedforward on β (paper Sec. V-A) and the static pressure that holds a pose.

Sign convention: a positive Δp_β produces a positive torque on β, and gravity acts on β with the
torque :math:`\\tau_g = -(M/2 + m)\\, g R_0 \\cos\\beta` [N·m] (the movable link's centre of mass
at R0/2, the load at R0). The feedforward cancels it at the set point:

.. math::

    \\Delta p_{\\beta, ff} = \\frac{(M g R_0/2 + m g R_0) \\cos \\beta_{SP}}{\\eta_\\beta(\\bar p)}
    \\quad [\\text{bar}].

α is not affected by gravity in the paper's model, so :math:`\\Delta p_{\\alpha, ff} = 0`.
Evaluated at 50 Hz with the controller, on the set point β_SP (without the ILC correction).
"""

from __future__ import annotations

import math

from softarm.control.feedback import LPVModelLike, Pair, clip_pbar


def gravity_torque_amplitude(model: LPVModelLike, mass_kg: float) -> float:
    """(M/2 + m) g R0 [N·m]: the gravity torque on β at β = 0."""
    return (model.link_mass_kg / 2.0 + mass_kg) * model.gravity_m_s2 * model.radius_m


def gravity_feedforward(
    model: LPVModelLike, beta_sp_rad: float, pbar_bar: float, mass_kg: float
) -> float:
    """Δp_β,ff [bar] that cancels gravity at the set point β_SP [rad].

    Parameters
    ----------
    model : LPVModelLike
        Identified model (η_β(p̄), M, R0, g).
    beta_sp_rad : float
        Set point of β [rad].
    pbar_bar : float
        Stiffness level p̄ [bar], used for η_β(p̄) (clipped to the model's range, as in the
        controller).
    mass_kg : float
        Load mass the controller assumes [kg].
    """
    eta = model.axis_params("beta", clip_pbar(model, pbar_bar)).eta
    return gravity_torque_amplitude(model, mass_kg) * math.cos(beta_sp_rad) / eta


def feedforward_pair(
    model: LPVModelLike, beta_sp_rad: float, pbar_bar: float, mass_kg: float
) -> Pair:
    """(Δp_α,ff, Δp_β,ff) = (0, gravity feedforward) [bar], for ``FeedbackController.step``."""
    return 0.0, gravity_feedforward(model, beta_sp_rad, pbar_bar, mass_kg)


def static_hold_dp(
    model: LPVModelLike, alpha_rad: float, beta_rad: float, pbar_bar: float, mass_kg: float
) -> Pair:
    """Static (Δp_α, Δp_β) [bar] that holds the pose (α, β) on the linear model plus gravity.

    :math:`\\Delta p_\\alpha = k_\\alpha \\alpha / \\eta_\\alpha`,
    :math:`\\Delta p_\\beta = k_\\beta \\beta / \\eta_\\beta + \\Delta p_{\\beta, ff}(\\beta)`.
    At steady state the controller's integrator supplies the stiffness part, the feedforward
    the gravity part.
    """
    pa = model.axis_params("alpha", clip_pbar(model, pbar_bar))
    pb = model.axis_params("beta", clip_pbar(model, pbar_bar))
    dp_alpha = pa.k * alpha_rad / pa.eta
    dp_beta = pb.k * beta_rad / pb.eta + gravity_feedforward(model, beta_rad, pbar_bar, mass_kg)
    return dp_alpha, dp_beta
