r"""The seal search: a lateral circle of the set point while the cup presses unsealed (50 Hz).

The cup seals only when its lip lands within a lateral tolerance of the object's face centre;
the stack knows the object's place, not its placement error. When the measured cup pressure
shows no seal by the top of the approach ramp (the cup meets the face before it, so a seal at
the first touch is measured by then), :class:`SealSearch` moves the angle set point around the
pick pose on a circle of lateral radius ρ [m] while the plan keeps pressing (the dwell, then
the retract until the cup leaves the face):

.. math::

    \delta\alpha_n = \frac{\rho}{R\cos\beta_0}\,a_n\cos\varphi_n,\qquad
    \delta\beta_n = \frac{\rho}{R}\,a_n\sin\varphi_n,\qquad
    \varphi_n = 2\pi\,\frac{n - n_0}{N_{rev}},

from the start sample :math:`n_0` on, R the arm's radius, :math:`\beta_0` the pick's β,
:math:`N_{rev}` samples per revolution and the envelope :math:`a_n = s((n - n_0 + 1)/N_e)`
(min-jerk :math:`s(\tau) = 10\tau^3 - 15\tau^4 + 6\tau^5`, :math:`N_e = \lceil N_{rev}/4\rceil`).
At the first sample a seal is measured, the offset is frozen and eased out to zero over
:math:`N_e` samples (the object is held at the pose it sealed at, then brought back to the
plan); without a seal the envelope falls as :math:`1 - s((n + 1 - n_{stop} + N_e)/N_e)`, zero
on the window's last sample :math:`n_{stop} - 1`. A trial that seals at the first touch never
searches. The offsets are set-point offsets, logged (``seal_search_<axis>_rad``), and the errors
and the learning are taken against the set point with them
(:func:`softarm.tasks.cycle_record.eject_offsets`).
"""

from __future__ import annotations

import math

from softarm.control.trajectories import min_jerk_at


class SealSearch:
    """The search of the module docstring over the samples ``window = (start, stop)``.

    Parameters
    ----------
    radius_m : float
        Lateral radius ρ [m] (0: no search).
    arm_radius_m : float
        R [m], the arm's radius from its description.
    beta0_rad : float
        The pick's β [rad] (α's lateral scale is R cos β).
    rev_steps : int
        Samples per revolution N_rev (≥ 4).
    window : (int, int)
        The search may start at ``start`` (the top of the approach ramp) and ends by ``stop``
        (the end of the retract).
    """

    def __init__(
        self,
        radius_m: float,
        arm_radius_m: float,
        beta0_rad: float,
        rev_steps: int,
        window: tuple[int, int],
    ) -> None:
        if radius_m < 0 or arm_radius_m <= 0 or rev_steps < 4:
            raise ValueError("seal search: radius ≥ 0, arm radius > 0 and ≥ 4 samples per turn")
        self.amp = (radius_m / (arm_radius_m * math.cos(beta0_rad)), radius_m / arm_radius_m)
        self.rev = rev_steps
        self.ease = math.ceil(rev_steps / 4)
        self.start, self.stop = window
        self.began: int | None = None
        self.frozen_at: int | None = None
        self.frozen = (0.0, 0.0)

    def observe(self, n: int, sealed: bool) -> None:
        """Sample n's measured seal state: begins the search at ``start`` when unsealed, freezes
        it at the first sealed sample after that (idempotent within a sample)."""
        if self.amp[1] == 0.0:
            return
        if self.began is None and n == self.start and not sealed:
            self.began = n
        elif self.began is not None and self.frozen_at is None and sealed and n > self.began:
            self.frozen = self._circle(n - 1)
            self.frozen_at = n - 1

    def _circle(self, n: int) -> tuple[float, float]:
        assert self.began is not None
        k = n - self.began
        rise = min_jerk_at((k + 1) / self.ease)
        a = rise * (1.0 - min_jerk_at((n + 1 - self.stop + self.ease) / self.ease))
        phi = 2.0 * math.pi * k / self.rev
        return self.amp[0] * a * math.cos(phi), self.amp[1] * a * math.sin(phi)

    def offset(self, n: int) -> tuple[float, float]:
        """The set-point offset (δα, δβ) [rad] at sample n (zero outside the search)."""
        if self.began is None or n < self.began or n >= self.stop:
            return 0.0, 0.0
        if self.frozen_at is not None and n > self.frozen_at:
            w = 1.0 - min_jerk_at((n - self.frozen_at) / self.ease)
            return w * self.frozen[0], w * self.frozen[1]
        return self._circle(n)

    @property
    def searched(self) -> bool:
        """Whether the search began in this trial."""
        return self.began is not None
