r"""A release on a downward swing, for an object too light for any static release pose.

The static schedule (:func:`softarm.tasks.eject_schedule.eject_offset`) tilts the cup down by
at most :math:`\delta\beta_{max}` (the object's bottom ``clearance_m`` above the box's rim).
For a light object that bound saturates: the ejector's :math:`\Delta v = I/m` (0.4 m/s at
0.05 kg) still carries it 25–30 mm past the box centre over the flight from the lowest allowed
pose, and the worst landing over the ejector's spread stays above the target. That offset is
what the ballistic model *predicts* at the saturated pose; on the twin it lands within 1–2 mm of
the model's landing for the drawn impulse.

With the box's half-width known the schedule first goes lower over the opening (the object's
bottom down to the opening's plane, :func:`softarm.tasks.eject_schedule.over_opening`): a
static pose whose part below the rim bound is a descent over the place dwell
(:attr:`ReleasePlan.descent_rad`). The swing, opt-in, is for what even that leaves.

The remaining lever is the tip's own velocity at the release: moving down at
:math:`R_0\dot\beta` it shortens the fall to the opening's plane, and with it the horizontal
travel :math:`\Delta v_h t^*`. The swing is a min-jerk of the β offset
:math:`\delta\beta(t) = \delta\beta_s + A\,s(\tau)`, :math:`s(\tau) = 10\tau^3 - 15\tau^4 +
6\tau^5`, :math:`\tau = \tau_r + t/T` (t from the planned release), from the held tilt
:math:`\delta\beta_s` down to :math:`-\delta\beta_{max}` (:math:`A = -\delta\beta_{max} -
\delta\beta_s \le 0`), so the held object never goes below the static bound; the release falls at
:math:`\tau_r`, where the tip is at :math:`\delta\beta_s + A s(\tau_r)` moving at
:math:`\dot\beta = A s'(\tau_r)/T` [rad/s]. It starts after the carry (in the place dwell) and
ends before the return: :math:`\tau_r T \le` place dwell + release delay,
:math:`(1 - \tau_r) T \le` ejection + release hold − release delay, and
:math:`T \ge` ``pick_and_place.eject_swing_min_s``.

:func:`release_plan` keeps the static pose whenever its worst predicted landing is within the
target (every object the static schedule already handles, the paper's 0.2 kg included, is
unchanged); otherwise it searches (δα, δβ_s, T, τ_r) for the swing with the slowest release
rate |β̇| (then the smallest |δα|) whose worst landing
over the impulses :math:`I(1 + s\,\sigma_{rel})`, s ∈ {−1.5, 0, 1.5}, plus the measured residual,
is within the target, else the plan with the smallest worst landing (static included).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softarm.control.trajectories import min_jerk_at
from softarm.tasks.eject_schedule import (
    EjectModel,
    beta_bound_rad,
    eject_offset,
    measured_landing_offset,
    spread_impulses,
)

TAUS = (0.5, 0.6, 0.7)
N_BETA = 5
N_T = 4


@dataclass(frozen=True)
class ReleasePlan:
    r"""The release: the held offset (δα, δβ_s) [rad] and the β swing through the release.

    ``swing_rad`` (A ≤ 0), ``swing_s`` (T [s], 0: no swing), ``swing_tau`` (:math:`\tau_r`),
    ``release_s``: the planned release after the ejection command [s] (the release delay).
    ``descent_rad`` (D ≤ 0) over ``descent_s`` (T_d [s]): the part of a static pose below the
    rim bound (:func:`softarm.tasks.eject_schedule.over_opening`), a min-jerk
    :math:`D\,s(1 + t/T_d)` over the place dwell, from its start (t = −T_d) to the command
    (t = 0), held after it."""

    dalpha_rad: float
    dbeta_rad: float
    swing_rad: float = 0.0
    swing_s: float = 0.0
    swing_tau: float = 0.5
    release_s: float = 0.0
    descent_rad: float = 0.0
    descent_s: float = 0.0

    @property
    def moves(self) -> bool:
        """Whether the β set point moves after the carry (a swing or a descent)."""
        return (self.swing_s > 0.0 and self.swing_rad != 0.0) or self.descent_rad != 0.0

    def beta(self, t_s: float) -> tuple[float, float]:
        """(δβ [rad], δβ̇ [rad/s]) at ``t_s`` [s] after the ejection command (module docstring)."""
        if self.descent_rad != 0.0 and self.descent_s > 0.0:
            tau = min(max(1.0 + t_s / self.descent_s, 0.0), 1.0)
            ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / self.descent_s
            return self.dbeta_rad + self.descent_rad * min_jerk_at(tau), self.descent_rad * ds
        if self.swing_s <= 0.0 or self.swing_rad == 0.0:
            return self.dbeta_rad, 0.0
        tau = min(max(self.swing_tau + (t_s - self.release_s) / self.swing_s, 0.0), 1.0)
        s = min_jerk_at(tau)
        ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / self.swing_s
        return self.dbeta_rad + self.swing_rad * s, self.swing_rad * ds

    def at_release(self) -> tuple[float, float, float]:
        """(δα, δβ [rad], β̇ [rad/s]) of the tip at the planned release."""
        b, rate = self.beta(self.release_s)
        return self.dalpha_rad, b, rate


def plan_landing(
    em: EjectModel, mass_kg: float, plan: ReleasePlan, impulse_ns: float, t_s: float | None = None
) -> tuple[float, float]:
    """Predicted landing offset (y, z) [m] of a release in the planned state at ``t_s`` after
    the command (None: the planned release), the tip moving as planned."""
    da, b, rate = plan.at_release() if t_s is None else (plan.dalpha_rad, *plan.beta(t_s))
    th = (math.radians(em.place_alpha_deg) + da, math.radians(em.place_beta_deg) + b)
    return measured_landing_offset(em, mass_kg, th, (0.0, rate), impulse_ns)


def release_plan(
    em: EjectModel,
    mass_kg: float,
    sigma_kg: float = 0.0,
    residual_m: tuple[float, float] = (0.0, 0.0),
    window_s: tuple[float, float] = (0.0, 0.0),
    release_s: float = 0.0,
    swing: bool = True,
) -> ReleasePlan:
    """The release plan for an object believed to weigh ``mass_kg`` (module docstring).

    ``window_s``: (place dwell, ejection + release hold) [s], the time before and after the
    command the swing may use; ``release_s``: the release delay [s]. ``em.swing_min_s``: the
    shortest swing (None, or ``swing`` False: no swing, the static schedule alone)."""
    min_swing_s = em.swing_min_s
    dwell = window_s[0]
    da, db = eject_offset(em, mass_kg, sigma_kg=sigma_kg, residual_m=residual_m, inner=dwell > 0)
    impulses = spread_impulses(em, mass_kg, sigma_kg)
    ry, rz = residual_m
    b_max = beta_bound_rad(em)
    held = max(db, -b_max)  # the carry keeps the rim bound; below it: the descent in the dwell

    def worst(p: ReleasePlan) -> float:
        lands = [plan_landing(em, mass_kg, p, i) for i in impulses]
        return max(max(abs(y + ry), abs(z + rz)) for y, z in lands)

    if db < held:
        static = ReleasePlan(da, held, release_s=release_s, descent_rad=db - held, descent_s=dwell)
    else:
        static = ReleasePlan(da, db, release_s=release_s)
    best = (worst(static), static)
    if best[0] <= em.target_m or min_swing_s is None or not swing:
        return static
    da_max = math.radians(em.max_dalpha_deg)
    before, after = window_s[0] + release_s, window_s[1] - release_s
    cands = []
    for tau in TAUS:
        t_max = min(before / tau, after / (1.0 - tau))
        for t_sw in np.linspace(t_max, min_swing_s, N_T) if t_max >= min_swing_s else []:
            for b_s in np.linspace(0.0, -b_max, N_BETA)[:-1]:
                for a in np.linspace(-da_max, da_max, 9):
                    p = ReleasePlan(
                        float(a), float(b_s), float(-b_max - b_s), float(t_sw), tau, release_s
                    )
                    cands.append((abs(p.at_release()[2]), abs(float(a)), p))
    for _, _, p in sorted(cands, key=lambda c: c[:2]):  # the gentlest release first
        w = worst(p)
        if w <= em.target_m:
            return p
        if w < best[0]:
            best = (w, p)
    return best[1]
