r"""The grip-scheduled tracking policy of the pick-and-place cycle (:class:`GripScheduledPolicy`).

The load the controller assumes follows the *measured* grip (cup pressure), with an optional
online mass estimate when the object's mass is unknown (docs/mass_estimation.md).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from softarm.backends.base import Command, Measurement, Vacuum
from softarm.control.elongation import ElongationLoop
from softarm.control.mass_estimator import MassEstimate, MassEstimator, RateLimiter
from softarm.control.release_timing import ReleaseTiming
from softarm.tasks.eject_landing import LandingResidual, UpdatedLandingResidual, landing_residual
from softarm.tasks.eject_schedule import EjectModel
from softarm.tasks.eject_swing import ReleasePlan, release_plan
from softarm.tasks.grip import GripDetector
from softarm.tasks.release_sync import ReleaseSchedule
from softarm.tasks.seal import seal_lift_weight
from softarm.tasks.seal_search import SealSearch
from softarm.tasks.tracking import TrackingPolicy


class GripScheduledPolicy(TrackingPolicy):
    r"""Tracking policy whose load schedule follows the *measured* grip (not the twin's truth).

    Grip detection with hysteresis on the measured cup pressure :math:`p_v` [bar gauge]: gripped
    once :math:`p_v < p_{on}`, released once :math:`p_v > p_{off}` (:math:`p_{on} < p_{off}`).
    From the step the grip is detected, the grip level rises as the min-jerk
    :math:`g = s(\min(1, (t - t_g)/T_g))`, and it drops to 0 at once when the grip is lost. The
    scheduled load at sample n is :math:`m_n = g_n\,m` before the release phase starts and
    :math:`m_n = g_n\,m^{plan}_n` from then on (the planned ramp m → 0 over (E)): continuous
    except when an object is lost, which the plan cannot know.

    Grip supervision (reliability R8): if no grip is measured by sample ``confirm_by`` (the end
    of the dwell plus a time-out), and none by the end of the retract ``retract_end`` (the
    deadline is the later of the two), the pick *missed*: the policy holds the pick pose from the
    end of the retract with the vacuum off instead of carrying blindly. A grip measured during
    the retract is late, not missed: the carry starts gripped (the vacuum was on until then, so
    an earlier verdict would only have dropped a sealed object onto the tray; on the twin, an
    object 7.9 mm off its place seals 0.32 s after the first touch, whatever the cycle time).
    A grip lost before the release phase while the vacuum is on is a *lost load*: the policy
    holds where it is, vacuum off.
    Both are logged (``missed_pick``, ``load_lost``) and make the trial a failed, invalid one.

    Mass estimation (optional ``estimator``, :mod:`softarm.control.mass_estimator`): every step
    it is fed the measured angles and bellows pressures; the seal events reset it (sealed once
    :math:`p_v <` ``seal_on_bar``, a sample before ``grip_on_bar`` is passed: the prior; the grip
    gone: no load). With ``use_estimate`` the load the controller assumes is
    :math:`\tilde m_n`, the estimate through the rate limiter (``limiter``: from the prior's
    centre at the seal, fast up, slow down) from the seal on, times
    :math:`m^{plan}_n/m` over the release; otherwise the configured ``m`` with the grip ramp.
    With ``use_estimate`` the β set point also rises by ``seal_lift_rad`` from the seal
    (:func:`softarm.tasks.seal.seal_lift_weight`, ``seal_lift_steps`` samples).
    Logged per step: ``mass_est_kg``, ``mass_sigma_kg``, ``mass_sched_kg``,
    ``mass_active_alpha``/``_beta`` (the excitation gate), ``sealed``, ``seal_lift_beta_rad``.

    Elongation feedback (optional ``elongation``, :mod:`softarm.control.elongation`): the
    measured radius ``meas.radius_m`` and the seal state give δp̄, added to the plan's p̄ (the
    pick's approach, dwell and retract; none once the policy holds). Logged: ``radius_m``
    (measured), ``elong_ref_m``, ``elong_dpbar_bar``.

    Seal search (optional ``seal_search``, :mod:`softarm.tasks.seal_search`): no seal measured
    by the top of the approach ramp, the set point circles the pick pose while the cup presses;
    logged ``seal_search_alpha_rad``/``_beta_rad`` (offsets of the set point, as the lift).

    Ejection (optional ``eject``): the release plan (pose offset, and for an object too light
    for a static pose a β swing through the release, :mod:`softarm.tasks.eject_swing`) is
    decided at the start of the carry from the believed mass, its σ and the measured landing
    residual at that mass (``eject_residual``, :mod:`softarm.tasks.eject_landing`; None: none);
    logged: ``eject_release_rate_rad_s`` (the planned β̇ at the release). A cycle with a swing
    or a descent over the place dwell (a light object's pose below the rim bound, over the
    opening) does not update the release-delay estimate: the motion's own second difference of
    the error around the command would be read as a late release. At the first sample of
    (E) the policy logs the residual of this cycle, ``eject_residual_y_m``/``_z_m`` (NaN on the
    other samples), from the measured frames of samples E−2…E.

    Ejection boost (optional ``boost``, :mod:`softarm.tasks.eject_boost`): the raised gain of
    the window around the ejection, on the loop or on the deviation from the nominal prediction
    (logged ``kappa_factor``).
    """

    def __init__(
        self,
        *args: Any,
        load_kg: float,
        release_start: int,
        grip_on_bar: float,
        grip_off_bar: float,
        ramp_steps: int,
        confirm_by: int | None = None,
        retract_end: int = 0,
        estimator: MassEstimator | None = None,
        limiter: RateLimiter | None = None,
        use_estimate: bool = False,
        eject: EjectModel | None = None,
        seal_on_bar: float | None = None,
        seal_lift_rad: float = 0.0,
        seal_lift_steps: int = 1,
        elongation: ElongationLoop | None = None,
        eject_residual: LandingResidual | UpdatedLandingResidual | None = None,
        release: ReleaseTiming | None = None,
        seal_search: SealSearch | None = None,
        boost: Any = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.boost = boost
        if boost is not None:
            self.controller = boost.install(self.controller)
        self.search = seal_search
        self.release = (
            None
            if release is None
            else ReleaseSchedule(
                self.model, self.traj, self.vacuum, release, self.controller.config.gravity_dir
            )
        )
        self._held_at_eject = False
        self.eject = eject
        self.residual = eject_residual
        self._frames: deque[tuple[float, float]] = deque(maxlen=3)
        self.offset = (0.0, 0.0)
        self.plan = ReleasePlan(0.0, 0.0)
        self._offset_step = -1  # the step whose release offset was decided
        t = self.traj
        self._carry, self._ret = t.phase("carry"), t.phase("return")
        if use_estimate and (estimator is None or limiter is None):
            raise ValueError("use_estimate needs an estimator and a rate limiter")
        self.estimator = estimator
        self.limiter = limiter
        self.use_estimate = use_estimate
        self.mass_belief = load_kg
        self.estimate: MassEstimate | None = None
        self.confirm_by = None if confirm_by is None else max(confirm_by, retract_end)
        self.retract_end = retract_end
        self.ever_gripped = False
        self.missed = False
        self.lost = False
        self.hold_at: int | None = None
        self.detector = GripDetector(grip_on_bar, grip_off_bar)
        # the seal: the load hangs on the cup from a vacuum below seal_on_bar on, which the
        # measured cup pressure passes a sample before grip_on_bar (docs/mass_estimation.md)
        seal_bar = grip_on_bar if seal_on_bar is None else seal_on_bar
        self.seal_detector = GripDetector(seal_bar, grip_off_bar)
        self.sealed_at: int | None = None
        self.lift = (seal_lift_rad if use_estimate else 0.0, max(1, seal_lift_steps))
        self.load_kg = load_kg
        self.release_start = release_start
        self.ramp = max(1, ramp_steps)
        self.gripped_at: int | None = None
        self.grip = 0.0
        self._step = 0
        self.elongation = elongation
        self.dpbar = 0.0

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        """Update the grip from ``meas.vacuum_bar``, the mass estimate, then the command."""
        pv = float(meas.vacuum_bar)
        if not self.detector.update(pv):
            self.gripped_at = None
        elif self.gripped_at is None:
            self.gripped_at = step
        was = self.sealed_at is not None
        if not self.seal_detector.update(pv):
            self.sealed_at = None
        elif self.sealed_at is None:
            self.sealed_at = step
        self._estimate(step, meas, was, self.sealed_at is not None)
        if self.search is not None:
            self.search.observe(step, self.sealed_at is not None)
        if self.gripped_at is None:
            self.grip = 0.0
        else:
            self.ever_gripped = True
            tau = min(1.0, (step - self.gripped_at) / self.ramp)
            self.grip = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        self._supervise_grip(step)
        self._step = step
        el = self.elongation
        if el is not None:
            sealed = self.sealed_at is not None
            self.dpbar = 0.0 if self.hold_at is not None else el.update(step, meas.radius_m, sealed)
        if self.boost is not None:  # the ejection boost at this sample
            self.boost.at_step(self.controller, step)
        cmd, info = super().command(step, time_s, meas)
        if self.boost is not None:
            info["kappa_factor"] = self.boost.window.factor(step)
        if el is not None:
            info["radius_m"] = float(meas.radius_m)
            info["elong_ref_m"] = el.ref_m
            info["elong_dpbar_bar"] = self.dpbar
        info["grip"] = self.grip
        info["sealed"] = float(self.sealed_at is not None)
        info["missed_pick"] = float(self.missed)
        info["load_lost"] = float(self.lost)
        if self.estimate is not None:
            info["mass_est_kg"] = self.estimate.mass_kg
            info["mass_sigma_kg"] = self.estimate.sigma_kg
            info["mass_active_alpha"] = float(self.estimate.active_alpha)
            info["mass_active_beta"] = float(self.estimate.active_beta)
        info["mass_sched_kg"] = self.mass_belief
        d = self._offset(step)
        info["eject_offset_alpha_rad"], info["eject_offset_beta_rad"] = d
        info["eject_release_rate_rad_s"] = self.plan.at_release()[2]
        info["seal_lift_beta_rad"] = self._lift(step)
        info["seal_search_alpha_rad"], info["seal_search_beta_rad"] = self._search(step)
        info["eject_residual_y_m"], info["eject_residual_z_m"] = self._residual(step, meas)
        if self.release is not None and self.hold_at is None:
            self.release.hold_sample(step, meas, (info["dp_alpha_bar"], info["dp_beta_bar"]))
            if not self.plan.moves:  # a swing's (a descent's) own Δ²e would mask the release's
                self.release.observe(step, meas, (info["sp_alpha_rad"], info["sp_beta_rad"]))
            info["release_delay_s"] = self.release.timing.delay_s
            info["release_load_dev_kg"] = self.release.load_dev_kg
        return cmd, info

    def _residual(self, n: int, meas: Measurement) -> tuple[float, float]:
        """The landing residual of this cycle [m] at the first sample of (E) (NaN elsewhere,
        and when no object is held or a frame of E−2…E is invalid)."""
        ok = bool(meas.valid)
        self._frames.append(
            (float(meas.alpha_rad), float(meas.beta_rad)) if ok else (math.nan, math.nan)
        )
        held = self.gripped_at is not None and self.hold_at is None
        if self.eject is None or n != self.release_start or not held or self.mass_belief <= 0:
            return math.nan, math.nan
        dt = float(self.traj.dt_s)
        frame_s = float(meas.capture_time_s - meas.time_s)  # frame E before the command
        r = landing_residual(self.eject, self.mass_belief, self.plan, self._frames, dt, frame_s)
        return (math.nan, math.nan) if r is None else r

    def _offset(self, n: int) -> tuple[float, float]:
        """The release-pose offset (δα, δβ) [rad] at sample n: decided from the believed mass
        at the start of the carry (:func:`softarm.tasks.eject_swing.release_plan`), the held
        part eased in over the carry (min-jerk), the β swing through the release (if any) from
        the place dwell on, all of it eased out over the return."""
        c, r = self._carry, self._ret
        if self.eject is not None and n == c.start and self._offset_step != n:
            self._offset_step = n  # decided once: command() and its log both ask at this step
            self.plan = self._plan()
            self.offset = (self.plan.dalpha_rad, self.plan.dbeta_rad)
        if n < c.start or n >= r.stop or self.hold_at is not None:
            return 0.0, 0.0
        if n < c.stop:
            tau = (n - c.start + 1) / (c.stop - c.start)
        elif n < r.start:
            tau = 1.0
        else:
            tau = 1.0 - (n - r.start + 1) / (r.stop - r.start)
        w = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        b = (
            self.plan.beta((n - self.release_start) * float(self.traj.dt_s))[0]
            if n >= c.stop
            else self.offset[1]
        )
        return w * self.offset[0], w * b

    def _plan(self) -> ReleasePlan:
        """The release plan for the believed mass, its σ and the measured residual at it."""
        assert self.eject is not None
        held = self.gripped_at is not None and self.hold_at is None
        m = self.mass_belief if held else 0.0
        if m <= 0:
            return ReleasePlan(0.0, 0.0)
        est = self.estimate if self.use_estimate else None
        sigma = est.sigma_kg if est is not None else 0.0
        res = self.residual(m) if self.residual is not None else (0.0, 0.0)
        dt, e = float(self.traj.dt_s), self.release_start
        window = ((e - self._carry.stop) * dt, (self._ret.start - e) * dt)
        delay = self.release.timing.delay_s if self.release is not None else 0.0
        # trials from a learnt state swing only where the learning measured swings at m̂
        swing = self.residual is None or self.residual.swing_share(m) >= 0.5
        return release_plan(
            self.eject, m, sigma, res, window_s=window, release_s=delay, swing=swing
        )

    def _release_weight(self, n: int) -> float | None:
        """Release weight at sample n (:class:`softarm.tasks.release_sync.ReleaseSchedule`);
        None outside its window, without ``release`` or once the policy holds."""
        if self.release is None or self.hold_at is not None:
            return None
        return self.release.weight(n, self.mass_belief)

    def _feedforward_mass(self, step: int, mass_kg: float) -> float:
        """Over the release window, the believed load times :math:`1 - w_n` less
        :math:`w_n Δm` (the measured deviation, 0 without it; the feedforward follows the
        designed release, not the measured grip, which is lost at the release as planned);
        elsewhere the scheduled load."""
        w = self._release_weight(min(step, self.traj.n_samples - 1))
        if w is None:
            return mass_kg
        assert self.release is not None and self.release.eject_at is not None
        if step <= self.release.eject_at:  # held as measured until the ejection command
            gripped = self.sealed_at if self.use_estimate else self.gripped_at
            self._held_at_eject = gripped is not None
        if not self._held_at_eject:
            return 0.0
        assert self.release is not None
        # the measured deviation Δm leaves with the believed load (softarm.control.release_load)
        return self.mass_belief * (1.0 - w) - self.release.load_dev_kg * w

    def _lift(self, n: int) -> float:
        """The seal lift on β at sample n [rad] (:func:`softarm.tasks.seal.seal_lift_weight`;
        none once the policy holds after a missed pick or a lost load)."""
        if self.lift[0] == 0.0 or self.hold_at is not None:
            return 0.0
        c = self._carry
        return self.lift[0] * seal_lift_weight(n, self.sealed_at, self.lift[1], (c.start, c.stop))

    def _search(self, n: int) -> tuple[float, float]:
        """The seal search's set-point offset at sample n [rad] (:mod:`softarm.tasks.seal_search`;
        none without a search or once the policy holds)."""
        if self.search is None or self.hold_at is not None:
            return 0.0, 0.0
        return self.search.offset(n)

    def _estimate(self, step: int, meas: Measurement, was: bool, now: bool) -> None:
        """Feed the estimator (grip events reset it) and update the believed mass."""
        est = self.estimator
        if est is None:
            return
        if now and not was:
            est.on_seal()
            if self.limiter is not None:
                # the schedule starts at the prior's centre (the estimator's, until it has data),
                # rises to the estimate fast and comes down slowly (docs/mass_estimation.md)
                self.limiter.reset(est.prior_mean)
        elif was and not now:
            est.on_release()
        if step >= self._carry.start and self.estimate is not None:
            # estimated over phase I, at the pose the calibration holds: held from the carry on
            # (elsewhere the pose-dependent model error would dominate the β regression)
            m_kg, sd = est.posterior() if est.loaded else (0.0, math.sqrt(est.P))
            self.estimate = MassEstimate(m_kg, sd, False, False)
        else:
            ok = bool(meas.valid) and math.isfinite(meas.alpha_rad) and math.isfinite(meas.beta_rad)
            theta = (float(meas.alpha_rad), float(meas.beta_rad)) if ok else None
            k = min(max(step - 1, 0), self.traj.n_samples - 1)  # p̄ applied over the last period
            p_bar = np.asarray(meas.p_bar, float)
            self.estimate = est.update(theta, p_bar, float(self.traj.pbar_bar[k]))
        if self.use_estimate and self.limiter is not None and now:
            self.mass_belief = self.limiter(self.estimate.mass_kg)

    def _supervise_grip(self, step: int) -> None:
        if self.hold_at is not None or self.confirm_by is None:
            return
        k = min(step, self.traj.n_samples - 1)
        before_release = k < self.release_start
        if not self.ever_gripped and k >= self.confirm_by and before_release:
            self.missed = True
            self.hold_at = max(k, self.retract_end)
        elif self.ever_gripped and self.gripped_at is None and before_release:
            if self.vacuum[k] == Vacuum.ON:
                self.lost = True
                self.hold_at = k
        if self.hold_at is not None:  # vacuum off from the hold on
            n_off = max(self.hold_at, k)
            self.vacuum[n_off:] = [Vacuum.OFF] * (len(self.vacuum) - n_off)

    def _reference(
        self, n: int, prefilter: bool = True
    ) -> tuple[float, float, float, float, float, float]:
        if self.hold_at is not None:
            n = min(n, self.hold_at)
        ref = super()._reference(n, prefilter and self.hold_at is None)  # a hold holds the pose
        k = min(n, self.traj.n_samples - 1)
        da, db = self._offset(n)
        sa, sb = self._search(n)
        da, db = da + sa, db + sb + self._lift(n)
        ref = (ref[0] + da, ref[1] + db, ref[2] + da, ref[3] + db, ref[4], ref[5])
        m = self.mass_belief
        w = self._release_weight(k)
        if w is not None:  # the load leaves the schedule in step with the release
            plan = m * (1.0 - min(max(w, 0.0), 1.0))
        elif k >= self.release_start:  # the planned release ramp m -> 0, scaled to the belief
            plan = float(self.traj.mass_kg[k]) * (m / self.load_kg if self.load_kg > 0 else 0.0)
        else:
            plan = m
        # known mass: the grip ramp softens the scheduled load's step at the seal; unknown: the
        # estimate (prior centre at the seal, then the data) is the schedule, from the seal on
        held = 1.0 if self.sealed_at is not None else 0.0
        return (*ref[:4], ref[4] + self.dpbar, (held if self.use_estimate else self.grip) * plan)
