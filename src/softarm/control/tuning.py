"""Choice of the loop gains κ_i from the identified model (no hand tuning per arm).

With the controller's zeros cancelling the mechanical poles (:mod:`softarm.control.feedback`),
the loop gain of axis i is

.. math:: L_i(s) = \\frac{\\kappa_i \\eta_i(\\bar p)}{s (T_i s + 1)}

whatever k_i, d_i and the load. Its crossover frequency is ω_c ≈ κ_i η_i for ω_c T_i ≪ 1, so

.. math:: \\kappa_i = \\frac{\\omega_c}{\\eta_i(\\bar p_{nom})} \\quad [\\text{bar}/(\\text{N·m·s})]

gives both axes, and any arm variant (stiffer, softer, weaker bellows), the same crossover ω_c
[rad/s] at the nominal stiffness p̄_nom (the middle of the identified range). Off the nominal p̄,
κη varies only as much as η does over the range.

What bounds ω_c on the default twin is not the stability of the loop: the realised sampled loop
stays stable over the whole (p̄, m) grid up to 25 rad/s, and keeps 45° and 6 dB up to 18 rad/s
(:mod:`softarm.control.margins`, docs/feedback.md). It is (i) the serial learning on top: its
certificate covers one sample more delay than its nominal model, and the faster the loop, the
more that plant differs; the joint pick-and-place certificate's ρ reaches 1 at ≈ 13.8 rad/s;
and (ii) the pole-zero cancellation's sensitivity to the *scheduled* mass (the cancelled,
lightly damped modes stay in the loop): the mis-scheduling the loop tolerates shrinks as ω_c
rises (0.148 kg over-scheduled at m = 0 with 10 rad/s, 0.065 kg with 18 rad/s).

Crossover from a phase margin
-----------------------------
With the arm's transport delay τ (:attr:`LPVModel.transport_delay_s`), the motion-capture latency
τ_m and half a sample of hold, the loop gain is, per axis,

.. math:: L(i\\omega) = \frac{\\kappa\\eta}{i\\omega (T i\\omega + 1)(\tau_f i\\omega + 1)}
    e^{-i\\omega (\tau + \tau_m + dt/2)},

so its phase margin at the gain crossover ω is

.. math:: \varphi_m(\\omega) = 90° - \arctan(\\omega T) - \arctan(\\omega \tau_f)
    - \\omega (\tau + \tau_m + dt/2) \\cdot 180°/\\pi,

strictly decreasing in ω. :func:`crossover_for_phase_margin` solves :math:`\varphi_m(\\omega) =
\varphi_{target}` by bisection (T the larger of the two axes at p̄_nom) and returns
:math:`\\omega_c = \\kappa\\eta = \\omega \\sqrt{1 + \\omega^2 T^2} \\sqrt{1 + \\omega^2 \tau_f^2}`,
the κη that puts the gain crossover there. The stack takes the smaller of this and
``control.crossover_max_rad_s`` (10 rad/s: what the learning and the mass schedule tolerate
with margin, see above). On the default twin (T ≈ 3 ms, τ = 0, τ_m = 5 ms, τ_f = 10 ms,
dt = 20 ms) the default ``control.phase_margin_deg`` = 50° allows ≈ 25 rad/s, so the bound
gives exactly the 10 rad/s the stack was tuned at (74° would give 9.98 rad/s); with a transport
delay of 0.1 s the margin gives ≈ 5 rad/s, with 0.3 s ≈ 2.3 rad/s.
"""

from __future__ import annotations

import math

from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.model.params import AXES


def kappa_from_crossover(
    model: LPVModelLike, crossover_rad_s: float, pbar_nominal_bar: float | None = None
) -> tuple[float, float]:
    """(κ_α, κ_β) = ω_c / η_i(p̄_nom) [bar/(N·m·s)] from the identified η.

    Parameters
    ----------
    model : LPVModelLike
        Identified LPV model.
    crossover_rad_s : float
        Desired loop crossover ω_c = κη [rad/s], > 0.
    pbar_nominal_bar : float, optional
        p̄ at which η is taken [bar]; default the middle of ``model.pbar_range_bar``.
    """
    if not crossover_rad_s > 0.0:
        raise ValueError(f"crossover_rad_s must be > 0, got {crossover_rad_s!r}")
    lo, hi = model.pbar_range_bar
    p = 0.5 * (lo + hi) if pbar_nominal_bar is None else min(max(pbar_nominal_bar, lo), hi)
    eta_a = model.axis_params("alpha", p).eta
    eta_b = model.axis_params("beta", p).eta
    if not (eta_a > 0.0 and eta_b > 0.0):
        raise ValueError(f"identified η must be > 0, got η_α = {eta_a!r}, η_β = {eta_b!r}")
    return crossover_rad_s / eta_a, crossover_rad_s / eta_b


def transport_delay_s(model: object) -> float:
    """τ [s] of a model (0 for model-likes without the attribute)."""
    return float(getattr(model, "transport_delay_s", 0.0) or 0.0)


def crossover_for_phase_margin(
    model: LPVModelLike,
    phase_margin_deg: float,
    *,
    tau_f_s: float,
    dt_s: float,
    measurement_delay_s: float,
    pbar_nominal_bar: float | None = None,
) -> float:
    """ω_c = κη [rad/s] whose loop has the phase margin ``phase_margin_deg`` (module docstring).

    Parameters
    ----------
    model : LPVModelLike
        Identified model (T at p̄_nom, default mid-range; τ from ``transport_delay_s``).
    phase_margin_deg : float
        Target φ_m [°], in (0, 90).
    tau_f_s, dt_s, measurement_delay_s : float
        Roll-off τ_f, controller period and motion-capture latency [s].
    """
    if not 0.0 < phase_margin_deg < 90.0:
        raise ValueError(f"phase_margin_deg must be in (0, 90), got {phase_margin_deg!r}")
    lo, hi = model.pbar_range_bar
    p = 0.5 * (lo + hi) if pbar_nominal_bar is None else min(max(pbar_nominal_bar, lo), hi)
    lag = max(model.axis_params(a, p).T for a in AXES)
    dead = transport_delay_s(model) + measurement_delay_s + 0.5 * dt_s

    def margin(w: float) -> float:
        return 90.0 - math.degrees(math.atan(w * lag) + math.atan(w * tau_f_s) + w * dead)

    w_lo, w_hi = 0.0, math.pi / dt_s  # the margin falls from 90° at ω → 0
    if margin(w_hi) >= phase_margin_deg:
        w = w_hi
    else:
        for _ in range(100):
            w = 0.5 * (w_lo + w_hi)
            w_lo, w_hi = (w, w_hi) if margin(w) > phase_margin_deg else (w_lo, w)
        w = 0.5 * (w_lo + w_hi)
    return w * math.sqrt(1.0 + (w * lag) ** 2) * math.sqrt(1.0 + (w * tau_f_s) ** 2)


def tuned_config(
    model: LPVModelLike,
    crossover_rad_s: float = 5.0,
    tau_f_s: float = 0.01,
    dp_limit_bar: float | None = 1.5,
    dt_s: float = 0.02,
    kappa: tuple[float | None, float | None] = (None, None),
    pbar_nominal_bar: float | None = None,
    p_max_bar: float | None = None,
    pressure_margin_bar: float = 0.0,
) -> FeedbackConfig:
    """:class:`FeedbackConfig` with κ from :func:`kappa_from_crossover` unless in ``kappa``;
    the output limit is the cap ``dp_limit_bar`` and/or the bellows limit ``p_max_bar`` −
    ``pressure_margin_bar`` [bar] (:meth:`FeedbackConfig.output_region`)."""
    ka, kb = kappa_from_crossover(model, crossover_rad_s, pbar_nominal_bar)
    return FeedbackConfig(
        kappa_alpha=ka if kappa[0] is None else kappa[0],
        kappa_beta=kb if kappa[1] is None else kappa[1],
        tau_f_s=tau_f_s,
        dp_limit_bar=dp_limit_bar,
        dt_s=dt_s,
        p_max_bar=p_max_bar,
        pressure_margin_bar=pressure_margin_bar,
    )
