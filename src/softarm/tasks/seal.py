r"""The seal of an object of unknown mass: the schedule's start and the lift-off (50 Hz).

When the cup seals, the object's weight steps onto the arm within one sample period, before any
estimate exists (docs/mass_estimation.md, "The seal transient").

Start of the schedule
---------------------
Until the estimator has data the controller assumes :math:`m_s`; the torque error
:math:`(m_s - m)\,g R_0` accelerates the arm by :math:`(m_s - m)\,g R_0 / J(m)`,
:math:`J(m) = (m + M/4) R_0^2`: a light object is moved ``(hi + M/4)/(lo + M/4)`` times as far
per kg of error as a heavy one. :func:`seal_schedule_kg` is the :math:`m_s` that makes the worst
relative error equal at both ends of the prior [lo, hi],

.. math::

    \frac{m_s - lo}{lo + M/4} = \frac{hi - m_s}{hi + M/4}
    \;\Rightarrow\;
    m_s = \frac{lo\,(hi + M/4) + hi\,(lo + M/4)}{lo + hi + M/2},

i.e. the minimax of the initial acceleration error over the prior (0.11 kg for 0.05-0.35 kg and
M = 0.2 kg, against the centre's 0.2 kg).

Lift-off
--------
:func:`seal_lift_weight` is the share w ∈ [0, 1] of the β lift ``seal_lift_deg`` added to the set
point: min-jerk from the measured seal over ``n_rise`` samples, held to the carry, eased out
(min-jerk) over the carry, whose own lift takes over. The object rises clear of the tray while
the load transient and the estimate settle.
"""

from __future__ import annotations


def seal_schedule_kg(prior_kg: tuple[float, float], link_mass_kg: float) -> float:
    """:math:`m_s` [kg] (module docstring) for the prior ``(lo, hi)`` [kg] and link mass M [kg]."""
    lo, hi = prior_kg
    j = link_mass_kg / 4.0
    return (lo * (hi + j) + hi * (lo + j)) / (lo + hi + 2.0 * j)


def _min_jerk(tau: float) -> float:
    t = min(max(tau, 0.0), 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t**2)


def seal_lift_weight(n: int, sealed_at: int | None, n_rise: int, carry: tuple[int, int]) -> float:
    """Share of the seal lift at sample ``n`` (0 without a measured seal, after the carry)."""
    if sealed_at is None or n < sealed_at:
        return 0.0
    start, stop = carry
    if n < start:
        return _min_jerk((n - sealed_at + 1) / max(n_rise, 1))
    if n < stop:
        return 1.0 - _min_jerk((n - start + 1) / (stop - start))
    return 0.0
