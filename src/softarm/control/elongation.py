r"""Elongation feedback during the pick: the measured radius R closed on p̄ (docs/elongation.md).

The paper picks by an axial approach: p̄ ramps from :math:`\bar p_{lo}` to :math:`\bar p_{hi}`
and the arm lengthens with it, :math:`R = R_0 + g\,(\bar p - \bar p_0)` (paper Fig. 9), so that
the cup presses on the object's face. The ramp is feed-forward: a wrong :math:`R_0` or :math:`g`
(an arm that differs from its description) moves the reach, and the cup may not press hard
enough to seal. :class:`ElongationLoop` closes a loop on the measured R instead.

Reference and error (outer step n, period :math:`T_s`)
------------------------------------------------------
:math:`R^{ref}_n = R_0 + g\,(\bar p^{plan}_n - \bar p_0)` is the reach the plan assumes, from
the arm description (``arm.radius_m`` at ``arm.radius_ref_pressure_bar``, slope
``arm.elongation_m_per_bar``). The measurement of step n shows the p̄ applied over the last
period, so the error is :math:`e_n = R^{ref}_{n-1} - R_n` [m].

Control law (PI, normalised by the slope)
-----------------------------------------
.. math::

    \delta\bar p_n = \operatorname{sat}\big(I_n + k_p\,e_n / g\big), \qquad
    I_{n+1} = I_n + k_i\,e_n / g,

with :math:`\bar p_n = \bar p^{plan}_n + \delta\bar p_n` clamped to
:math:`[\bar p_{lo}, \bar p_{hi} + \Delta_{max}]` (the arm's p̄ range and
``pick_and_place.elongation.max_raise_bar``) and never above ``safety.max_pressure_bar``.
Anti-windup: :math:`I` is not integrated while the output sits on a limit and the error
pushes further into it. :math:`k_i` is the integral gain per step: with the response
:math:`R_n \approx g\,\bar p_{n-1}` (pressure loops ≈ 10 ms, slide 15 Hz: within one 20 ms
period) the loop is :math:`z^2 - z + k_i = 0`, stable for :math:`k_i < 1` and still for
:math:`k_i < 0.62` with one more period of lag (default 0.2: poles 0.72 and 0.28).

Phases: active over the approach and the dwell until the seal is measured (the cup pressure
below ``seal_on_bar``); from the seal :math:`\delta\bar p` is held; over the retract it fades
with the min-jerk :math:`(1 - s(\tau))`, so the carry runs at the plan's p̄. Before the
approach and after the retract :math:`\delta\bar p = 0`.

Fallback: a step whose R is NaN (no frame, a dropout, or a backend that does not measure R)
changes nothing (:math:`I` held, no proportional term); with no R at all the pick is the
feed-forward ramp exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class ElongationGains:
    """Settings of :class:`ElongationLoop` (see the module docstring for the law).

    Attributes
    ----------
    r0_m : float
        R at ``pbar0_bar`` [m] (arm description).
    slope_m_per_bar : float
        dR/dp̄ [m/bar], > 0 (arm description, or identified).
    pbar0_bar : float
        p̄ at which R = ``r0_m`` [bar].
    ki : float
        Integral gain per 50 Hz step (dimensionless, 0 < ki < 1).
    kp : float
        Proportional gain (dimensionless, ≥ 0).
    pbar_min_bar, pbar_max_bar : float
        Clamp of the commanded p̄ [bar].
    """

    r0_m: float
    slope_m_per_bar: float
    pbar0_bar: float
    ki: float
    kp: float
    pbar_min_bar: float
    pbar_max_bar: float

    def __post_init__(self) -> None:
        if not self.slope_m_per_bar > 0:
            raise ValueError(f"elongation slope must be > 0 m/bar, got {self.slope_m_per_bar}")
        if not 0 < self.ki < 1 or self.kp < 0:
            raise ValueError(f"elongation gains: need 0 < ki < 1, kp >= 0 (ki={self.ki})")
        if not self.pbar_min_bar < self.pbar_max_bar:
            raise ValueError("elongation: pbar_min_bar must be below pbar_max_bar")

    def reference_m(self, pbar_bar: float) -> float:
        """:math:`R^{ref} = R_0 + g (\\bar p - \\bar p_0)` [m]."""
        return self.r0_m + self.slope_m_per_bar * (pbar_bar - self.pbar0_bar)


class ElongationLoop:
    """The PI loop of the module docstring on one pick (one instance per trial).

    Parameters
    ----------
    gains : ElongationGains
        Reference, gains and clamp.
    pbar_plan_bar : ndarray
        The plan's p̄ per 50 Hz sample [bar].
    active : (int, int)
        Samples [start, stop) of the approach and the dwell (the loop integrates there).
    retract : (int, int)
        Samples [start, stop) of the retract (the held δp̄ fades to 0 there).
    closed : bool
        False: the reference and the error are computed (and logged) but δp̄ stays 0, i.e. the
        pick is the feed-forward ramp.
    """

    def __init__(
        self,
        gains: ElongationGains,
        pbar_plan_bar: NDArray[np.float64],
        active: tuple[int, int],
        retract: tuple[int, int],
        closed: bool = True,
    ) -> None:
        self.g = gains
        self.closed = closed
        self.plan = np.asarray(pbar_plan_bar, dtype=float)
        self.active = active
        self.retract = retract
        self.integ = 0.0
        self.held: float | None = None
        self.dpbar = 0.0
        self.error_m = math.nan
        self.ref_m = math.nan

    def _clamp(self, n: int, dp: float) -> tuple[float, bool, bool]:
        """δp̄ clamped so that p̄ stays in the limits; whether it sits low / high."""
        p = float(self.plan[min(n, self.plan.size - 1)])
        lo, hi = self.g.pbar_min_bar - p, self.g.pbar_max_bar - p
        return min(max(dp, lo), hi), dp <= lo, dp >= hi

    def update(self, n: int, radius_m: float, sealed: bool) -> float:
        """δp̄ [bar] for sample n from the measured R [m] (NaN: none) and the seal state."""
        a0, a1 = self.active
        r0, r1 = self.retract
        k = min(max(n - 1, 0), self.plan.size - 1)
        self.ref_m = self.g.reference_m(float(self.plan[k]))
        self.error_m = self.ref_m - radius_m if math.isfinite(radius_m) else math.nan
        if n < a0 or n >= r1 or not self.closed:
            self.dpbar = 0.0
        elif n >= r0 or self.held is not None or sealed:
            if self.held is None:
                self.held = self.dpbar
            tau = 0.0 if n < r0 else (n - r0 + 1) / max(r1 - r0, 1)
            self.dpbar = self.held * (1.0 - tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2))
        elif n < a1 and math.isfinite(self.error_m):
            e = self.error_m / self.g.slope_m_per_bar  # [bar]
            out, low, high = self._clamp(n, self.integ + self.g.kp * e)
            if not ((high and e > 0) or (low and e < 0)):
                self.integ += self.g.ki * e
            self.dpbar = out
        else:  # no measurement: keep δp̄ (I held, no proportional term)
            self.dpbar = self._clamp(n, self.integ)[0]
        return self.dpbar
