r"""The effective release delay δ, learnt from trial to trial from the measured release.

The release feedforward (:mod:`softarm.control.release_ff`) times the removal of the load's
gravity compensation to δ [s] after the ejection command, through the identified pressure
response. What matters is δ *relative to that response*: an ejector that purges in 3 ms behind
bellows whose large steps lag the identified small-signal :math:`T` by a few ms acts like a
release earlier than 3 ms. Neither is seen at 50 Hz (the cup pressure is purged within the
period), but their mismatch is: a release the feedforward anticipates too late leaves the
bellows pushing, and the arm rises in the first period after the command.

The measured sign of it is the second difference of the error :math:`e = SP - y` over the
samples around the command, :math:`\Delta^2 e = e_{k_E+1} - 2 e_{k_E} + e_{k_E-1}` (a smooth
motion, e.g. the learnt correction's, has none; the first post-release frame is still free of
the link's flexible mode, which the release excites later). With the model's sensitivity
:math:`s = \partial\Delta^2 e/\partial\delta`
(:func:`softarm.control.release_ff.release_sensitivity`) and its prediction
:math:`\Delta^2 \hat e` for the release at δ, :math:`\Delta^2 e - \Delta^2 \hat e \approx
s\,(\delta_{true} - \delta)`, and the update after each trial is the damped Newton step

.. math:: \delta_{j+1} = \delta_j + \gamma\,(\Delta^2 e_j - \Delta^2 \hat e_j) / s_j, \qquad
    |\delta_{j+1} - \delta_j| \le \Delta_{max},

from the configured belief :math:`\delta_0` (``pick_and_place.release_delay_s``). The joint
learning runs it (each iteration is a trial); the trials after it use the last estimate,
fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from softarm.control.release_load import LoadReference


@dataclass
class ReleaseTiming:
    """The stack's estimate of the effective release delay [s] and its updates.

    Attributes
    ----------
    delay_s : float
        Current estimate δ [s], within [``lo_s``, ``hi_s``].
    gain : float
        Newton step factor γ, in (0, 1].
    max_step_s : float
        Largest change per trial Δ_max [s].
    frozen : bool
        No updates (the trials after the learning).
    lo_s, hi_s : float
        Range of δ [s] (the design window of the feedforward).
    history : list of dict
        One entry per update: the measured Δ²e [rad], the sensitivity [rad/s], δ before and
        after [s].
    load : LoadReference or None
        The learnt offset of the measured load before the release from the believed one
        (:mod:`softarm.control.release_load`); None: the believed load is removed.
    """

    delay_s: float
    gain: float = 0.5
    max_step_s: float = 0.002
    frozen: bool = False
    lo_s: float = -0.02
    hi_s: float = 0.04
    history: list[dict[str, float]] = field(default_factory=list)
    load: LoadReference | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.delay_s) and self.lo_s <= self.delay_s <= self.hi_s):
            raise ValueError(
                f"release_delay_s must be in [{self.lo_s:g}, {self.hi_s:g}] s, got {self.delay_s!r}"
            )
        if not 0.0 < self.gain <= 1.0:
            raise ValueError(f"gain must be in (0, 1], got {self.gain!r}")

    def update(self, d2e_rad: float, sensitivity_rad_s: float, predicted_rad: float = 0.0) -> float:
        """One trial's measured Δ²e [rad], the model's prediction of it for the release at δ
        [rad] and its sensitivity [rad/s]; returns the new δ [s].
        Ignored when frozen, non-finite or with a sensitivity below 0.05 rad/s (no information)."""
        ok = all(math.isfinite(v) for v in (d2e_rad, sensitivity_rad_s, predicted_rad))
        if self.frozen or not ok or abs(sensitivity_rad_s) < 0.05:
            return self.delay_s
        # Δ²e − Δ²e_pred ≈ s (δ_true − δ)
        step = self.gain * (d2e_rad - predicted_rad) / sensitivity_rad_s
        step = min(max(step, -self.max_step_s), self.max_step_s)
        new = min(max(self.delay_s + step, self.lo_s), self.hi_s)
        self.history.append(
            {"d2e_rad": d2e_rad, "predicted_rad": predicted_rad,
             "sensitivity_rad_s": sensitivity_rad_s,
             "delay_before_s": self.delay_s, "delay_s": new}
        )  # fmt: skip
        self.delay_s = new
        return new
