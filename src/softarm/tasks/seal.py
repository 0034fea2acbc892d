r"""The seal lift of an object of unknown mass (50 Hz; docs/mass_estimation.md, "The seal").

When the cup seals, the object's weight steps onto the arm within one sample period, before any
estimate exists; until the schedule has the estimate (a few samples) the arm swings by the
schedule's error, and an object that is pushed more than 2° below its pick pose hits the tray.
:func:`seal_lift_weight` is the share w ∈ [0, 1] of the β lift ``pick_and_place.seal_lift_deg``
added to the set point: min-jerk :math:`s(\tau) = 10\tau^3 - 15\tau^4 + 6\tau^5` from the measured
seal over ``n_rise`` samples, held to the carry, eased out (min-jerk) over the carry, whose own
lift takes over. The object rises clear of the tray while the load transient and the estimate
settle; the set point with the lift is what the errors and the learning are taken against.
"""

from __future__ import annotations

from softarm.control.trajectories import min_jerk_at


def seal_lift_weight(n: int, sealed_at: int | None, n_rise: int, carry: tuple[int, int]) -> float:
    """Share of the seal lift at sample ``n`` (0 without a measured seal, and from the end of
    the carry ``carry = (start, stop)`` on)."""
    if sealed_at is None or n < sealed_at:
        return 0.0
    start, stop = carry
    if n < start:
        return min_jerk_at((n - sealed_at + 1) / max(n_rise, 1))
    if n < stop:
        return 1.0 - min_jerk_at((n - start + 1) / (stop - start))
    return 0.0
