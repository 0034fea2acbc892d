r"""Pick-and-place trials and joint learning over the whole cycle (paper Sec. VI-B).

A *cycle trial* is one learning trial (:class:`softarm.tasks.learning.TrackingTrial`: reset with
the trial's own disturbances, pre-roll, the cycle with its gripper commands and the current
serial correction). Everything the learning and the task decide comes from what the stack
measures (:func:`measure_grip`): the cup pressure (a grip measured by the end of the pick, its
loss before the release, its end after the ejection), the motion capture's frame validity, and
the supervisor's and the grip-scheduled policy's flags (trip, protective stop, ``missed_pick``,
``load_lost``).

For learning, a trial whose measured grip differs from the plan (``load_lost``: grip lost in
transit; ``not_released``: grip still measured after the ejection) is a *bad trial*: its errors
do not belong to the planned mass schedule, so the driver skips its update. A *missed pick* (no
grip measured) still teaches the pick: phase I is learnt, the rest of the cycle is masked. A
trial that carried and released the object is a valid learning trial whatever became of the
object afterwards: its tracking errors are exactly what the learning must remove.

The experiment's *score* is separate: an optional callable handed in by the caller returns a
:class:`Score` (on the twin: the simulator's physical verdict from its ground truth — seal, tray
collision, landing in the box; this module never sees the twin). It is called after the trial has
been decided, stored in the trial record as ``success``/``cause``/``landing_offset_m`` with
``score_source``, and never read by the learning or the task logic.

Errors are :math:`e_n = SP_n - y_n` of the measured angles [deg]; the (E) errors are
:math:`\max_{n \in E} |e_n|` over the ejection phase and, "during and after" (paper Fig. 10),
over (E) plus the release hold.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Command, Measurement, Vacuum
from softarm.config import StackConfig
from softarm.control.mass_estimator import (
    MassEstimate,
    MassEstimator,
    MassEstimatorConfig,
    RateLimiter,
)
from softarm.ilc import TrialOutcome
from softarm.ilc.lifted import output_window
from softarm.model.params import AXES
from softarm.results import append_manifest, read_manifest
from softarm.runner import RunLog
from softarm.tasks.cycle import Cycle
from softarm.tasks.eject_schedule import EjectModel, eject_offset
from softarm.tasks.learning import TrackingTrial, preroll_samples
from softarm.tasks.tracking import TrackingPolicy

Array = NDArray[np.float64]
MIN_VALID_FRAMES = 0.8  # below this fraction of valid motion-capture frames a trial is void
# Paper Sec. VI-B (real arm): 50 of 50 consecutive successes, (E) max errors ≈ 0.5°, 2.78 s.
PAPER = {
    "successes": 50,
    "trials": 50,
    "eject_max_error_deg": {"alpha": 0.5, "beta": 0.5},
    "cycle_time_s": 2.78,
    "joint_iterations": 33,
    "iteration0": "uncontrolled deposition without learning (no rate given)",
}


class GripDetector:
    """Grip from the measured cup pressure :math:`p_v` [bar gauge], with hysteresis.

    Gripped once :math:`p_v < p_{on}`, released once :math:`p_v > p_{off}`
    (:math:`p_{on} < p_{off}`); a non-finite sample changes nothing.
    """

    def __init__(self, on_bar: float, off_bar: float) -> None:
        if not on_bar < off_bar:
            raise ValueError("grip_on_bar must be below grip_off_bar")
        self.on, self.off = on_bar, off_bar
        self.gripped = False

    def update(self, pv_bar: float) -> bool:
        """Feed one sample; returns whether the grip is held after it."""
        if math.isfinite(pv_bar):
            if not self.gripped and pv_bar < self.on:
                self.gripped = True
            elif self.gripped and pv_bar > self.off:
                self.gripped = False
        return self.gripped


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
    of the dwell plus a time-out), the pick *missed*: the policy finishes the retract, then holds
    the pick pose with the vacuum off instead of carrying blindly. A grip lost before the release
    phase while the vacuum is on is a *lost load*: the policy holds where it is, vacuum off.
    Both are logged (``missed_pick``, ``load_lost``) and make the trial a failed, invalid one.

    Mass estimation (optional ``estimator``, :mod:`softarm.control.mass_estimator`): every step
    it is fed the measured angles and bellows pressures; the grip events reset it (seal: the
    prior; grip gone: no load). With ``use_estimate`` the load the controller assumes is the
    estimate through the rate limiter (``limiter``), :math:`m = g_n\,\tilde m_n` before the
    release and :math:`g_n\,\tilde m_n\,m^{plan}_n/m` over it; otherwise the configured ``m``.
    Logged per step: ``mass_est_kg``, ``mass_sigma_kg``, ``mass_sched_kg``,
    ``mass_active_alpha``/``_beta`` (the excitation gate).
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
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.eject = eject
        self.offset = (0.0, 0.0)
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
        self.confirm_by = confirm_by
        self.retract_end = retract_end
        self.ever_gripped = False
        self.missed = False
        self.lost = False
        self.hold_at: int | None = None
        self.detector = GripDetector(grip_on_bar, grip_off_bar)
        self.load_kg = load_kg
        self.release_start = release_start
        self.ramp = max(1, ramp_steps)
        self.gripped_at: int | None = None
        self.grip = 0.0
        self._step = 0

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        """Update the grip from ``meas.vacuum_bar``, the mass estimate, then the command."""
        was = self.gripped_at is not None
        if not self.detector.update(float(meas.vacuum_bar)):
            self.gripped_at = None
        elif self.gripped_at is None:
            self.gripped_at = step
        self._estimate(step, meas, was, self.gripped_at is not None)
        if self.gripped_at is None:
            self.grip = 0.0
        else:
            self.ever_gripped = True
            tau = min(1.0, (step - self.gripped_at) / self.ramp)
            self.grip = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        self._supervise_grip(step)
        self._step = step
        cmd, info = super().command(step, time_s, meas)
        info["grip"] = self.grip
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
        return cmd, info

    def _offset(self, n: int) -> tuple[float, float]:
        """The release-pose offset (δα, δβ) [rad] at sample n: decided from the believed mass
        at the start of the carry (:func:`softarm.tasks.eject_schedule.eject_offset`), eased in
        over the carry (min-jerk), held to the return, eased out over the return."""
        c, r = self._carry, self._ret
        if self.eject is not None and n == c.start and self._offset_step != n:
            self._offset_step = n  # decided once: command() and its log both ask at this step
            held = self.gripped_at is not None and self.hold_at is None
            m = self.mass_belief if held else 0.0
            self.offset = eject_offset(self.eject, m) if m > 0 else (0.0, 0.0)
        if n < c.start or n >= r.stop or self.hold_at is not None:
            return 0.0, 0.0
        if n < c.stop:
            tau = (n - c.start + 1) / (c.stop - c.start)
        elif n < r.start:
            tau = 1.0
        else:
            tau = 1.0 - (n - r.start + 1) / (r.stop - r.start)
        w = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        return w * self.offset[0], w * self.offset[1]

    def _estimate(self, step: int, meas: Measurement, was: bool, now: bool) -> None:
        """Feed the estimator (grip events reset it) and update the believed mass."""
        est = self.estimator
        if est is None:
            return
        if now and not was:
            est.on_seal()
            if self.limiter is not None:
                # the schedule starts at the prior's upper end and comes down to the estimate:
                # a loop scheduled above its load stays stable, one scheduled 0.1-0.15 kg below
                # it does not (softarm.control.schedule_rate, docs/mass_estimation.md)
                self.limiter.reset(est.prior[1])
        elif was and not now:
            est.on_release()
        if step >= self._carry.start and self.estimate is not None:
            # estimated over phase I, at the pose the calibration holds: held from the carry on
            # (elsewhere the pose-dependent model error would dominate the β regression)
            m_kg = est.m if est.loaded else 0.0
            self.estimate = MassEstimate(m_kg, math.sqrt(est.P), False, False)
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

    def _reference(self, n: int) -> tuple[float, float, float, float, float, float]:
        if self.hold_at is not None:
            n = min(n, self.hold_at)
        ref = super()._reference(n)
        k = min(n, self.traj.n_samples - 1)
        da, db = self._offset(n)
        ref = (ref[0] + da, ref[1] + db, ref[2] + da, ref[3] + db, ref[4], ref[5])
        m = self.mass_belief
        if k >= self.release_start:  # the planned release ramp m -> 0, scaled to the belief
            plan = float(self.traj.mass_kg[k]) * (m / self.load_kg if self.load_kg > 0 else 0.0)
        else:
            plan = m
        # known mass: the grip ramp softens the scheduled load's step at the seal; unknown: the
        # estimate (prior centre at the seal, then the data) is the schedule, from the seal on
        held = 1.0 if self.gripped_at is not None else 0.0
        return (*ref[:5], (held if self.use_estimate else self.grip) * plan)


@dataclass(frozen=True)
class Score:
    """The experiment's score of one trial, from outside the stack (never read by it).

    On the twin this is the simulator's physical verdict from its ground truth (seal, tray
    collision, landing in the box: :func:`softarm.twin.scene.judge`); on hardware it could be an
    operator's or a camera's. ``source`` names who judged.
    """

    success: bool
    cause: str | None
    landing_offset_m: tuple[float, float] | None
    source: str
    truth: Mapping[str, Any] | None = None  # the judge's ground truth, e.g. the object's mass


ScoreFn = Callable[[], Score | None]  # None: nobody can judge (hardware)


@dataclass(frozen=True)
class MeasuredGrip:
    """What the stack measured of one cycle: grip (cup pressure) and motion-capture validity.

    Attributes
    ----------
    sealed : bool
        A grip was measured before the release phase.
    lost : bool
        After it, the grip was measured gone before the release phase with the vacuum on.
    released : bool
        The grip was measured gone after the release phase began (True if never gripped).
    frames_valid : float
        Fraction of valid motion-capture frames over the cycle (pre-roll excluded).
    """

    sealed: bool
    lost: bool
    released: bool
    frames_valid: float

    @property
    def deviation(self) -> str | None:
        """The first measured deviation from the plan, or None."""
        if not self.sealed:
            return "missed_pick"
        if self.lost:
            return "load_lost"
        if not self.released:
            return "not_released"
        if self.frames_valid < MIN_VALID_FRAMES:
            return "mocap_invalid"
        return None


def measure_grip(log: RunLog, cycle: Cycle, on_bar: float, off_bar: float) -> MeasuredGrip:
    """Replay the logged cup pressure through a :class:`GripDetector` against the plan.

    ``log`` row n is trajectory sample n; the release phase starts at the (E) phase.
    """
    t = cycle.trajectory
    n = t.n_samples
    release = t.phase("E").start
    det = GripDetector(on_bar, off_bar)
    sealed = lost = released = False
    for k, pv in enumerate(log.measured["vacuum_bar"][:n]):
        held = det.update(float(pv))
        if k < release:
            if held:
                sealed = True
            elif sealed and cycle.vacuum[k] == Vacuum.ON:
                lost = True
        elif sealed and not held:
            released = True
    pre = preroll_samples(t)
    frames = log.measured["valid"][pre:n] > 0.5
    return MeasuredGrip(
        sealed, lost, released or not sealed, float(np.mean(frames)) if frames.size else 0.0
    )


def eject_offsets(log: RunLog, axis: str, n: int) -> Array:
    """The release-pose offset the policy added to the set point of ``axis`` [rad], rows 0..n−1
    (zeros if it logged none)."""
    v = log.info.get(f"eject_offset_{axis}_rad")
    return np.zeros(n) if v is None else np.asarray(v[:n], dtype=float)


def cycle_errors(log: RunLog, cycle: Cycle) -> dict[str, Array]:
    """SP − measured [deg] per axis on the cycle samples (pre-roll cut; NaN on invalid frames).

    ``log`` row n is trajectory sample n (the trial runs N + 1 rows; the extra one is dropped).
    """
    n = cycle.trajectory.n_samples
    pre = preroll_samples(cycle.trajectory)
    valid = log.measured["valid"][:n] > 0.5
    out: dict[str, Array] = {}
    for a in AXES:
        sp = np.asarray(getattr(cycle.trajectory, f"{a}_rad"), dtype=float)
        sp = sp + eject_offsets(log, a, n)
        y = np.where(valid, log.measured[f"{a}_rad"][:n], np.nan)
        out[a] = np.degrees(sp - y)[max(pre - 1, 0) :]
    return out


def window_max(err: Mapping[str, Array], cycle: Cycle, window: slice) -> dict[str, float]:
    """max |e| [deg] per axis over ``window`` (indices of the pre-rolled trajectory)."""
    pre = max(preroll_samples(cycle.trajectory) - 1, 0)
    out: dict[str, float] = {}
    for a in AXES:
        e = err[a][window.start - pre : window.stop - pre]
        e = e[np.isfinite(e)]
        out[a] = float(np.max(np.abs(e))) if e.size else math.nan
    return out


def trial_summary(log: RunLog, cycle: Cycle) -> dict[str, Any]:
    """Measured part of a trial's record: (E) errors, cycle RMS/max errors [deg]."""
    err = cycle_errors(log, cycle)
    t = cycle.trajectory
    e_win = t.phase("E")
    post = slice(e_win.start, t.phase("release").stop)
    rms, mx = {}, {}
    for a in AXES:
        e = err[a][np.isfinite(err[a])]
        rms[a] = float(np.sqrt(np.mean(e**2))) if e.size else math.nan
        mx[a] = float(np.max(np.abs(e))) if e.size else math.nan
    return {
        "eject_max_error_deg": window_max(err, cycle, e_win),
        "post_eject_max_error_deg": window_max(err, cycle, post),
        "rms_error_deg": rms,
        "max_error_deg": mx,
    }


def mass_record(log: RunLog, cycle: Cycle) -> dict[str, Any]:
    """The mass estimate of a trial from the policy's logged values (measurements only): the
    estimate, its σ and the scheduled load at the start of the ejection [kg], the first sample
    after the seal at which σ fell below 10 % of the estimate (time to converge, from the seal
    [s]), and the release-pose offset [deg]."""
    info = log.info
    if "mass_est_kg" not in info:
        return {}
    t = cycle.trajectory
    e = t.phase("E").start
    est, sig = np.asarray(info["mass_est_kg"]), np.asarray(info["mass_sigma_kg"])
    grip = np.asarray(info.get("grip", np.zeros_like(est)))
    seal = int(np.argmax(grip > 0)) if np.any(grip[:e] > 0) else None
    conv = None
    if seal is not None:
        ok = np.nonzero((sig[seal:e] <= 0.1 * np.maximum(est[seal:e], 1e-9)) & (sig[seal:e] > 0))
        conv = float(ok[0][0] * t.dt_s) if ok[0].size else None
    return {
        "estimate_at_eject_kg": float(est[e]),
        "sigma_at_eject_kg": float(sig[e]),
        "scheduled_at_eject_kg": float(info["mass_sched_kg"][e]),
        "seal_sample": seal,
        "time_to_converge_s": conv,
        "eject_offset_deg": [
            float(np.degrees(info["eject_offset_alpha_rad"][e])),
            float(np.degrees(info["eject_offset_beta_rad"][e])),
        ],
    }


def score_record(score: Score | None) -> dict[str, Any]:
    """The score's fields of a trial record (``success`` None: nobody scored the trial)."""
    if score is None:
        return {
            "success": None,
            "cause": None,
            "landing_offset_m": None,
            "score_source": None,
            "truth": None,
        }
    return {
        "success": score.success,
        "cause": score.cause,
        "landing_offset_m": score.landing_offset_m,
        "score_source": score.source,
        "truth": dict(score.truth) if score.truth is not None else None,
    }


def _pick_only(mask: Mapping[str, Any], stop: int) -> dict[str, NDArray[np.bool_]]:
    """``mask`` with every lifted output from sample ``stop`` on masked (output j is sample
    j + 1)."""
    cut: dict[str, NDArray[np.bool_]] = {}
    for a, m in mask.items():
        arr = np.array(m, dtype=bool)
        arr[max(stop - 1, 0) :] = False
        cut[a] = arr
    return cut


def _masked(mask: Any, start: int, stop: int) -> NDArray[np.bool_]:
    """``mask`` with the lifted outputs of samples start..stop−1 masked (output j: sample j+1)."""
    arr = np.array(mask, dtype=bool)
    arr[max(start - 1, 0) : max(stop - 1, 0)] = False
    return arr


class CycleTrial:
    """Learning-driver trial function: a :class:`TrackingTrial` of the cycle, decided from
    measurements (:meth:`measure`), then scored (:meth:`run`).

    ``grip_on_bar``/``grip_off_bar`` are the grip thresholds of :class:`GripDetector`
    (``pick_and_place.grip_on_bar``/``grip_off_bar``). ``score`` is the experiment's judge
    (:class:`Score`); it is called only after the trial is decided, and only to record the score.
    After each call :attr:`last` holds the manifest record and :attr:`last_log` the run log.

    ``unlearnt_seal`` (an object of unknown mass): the seal transient, from the measured seal to
    the end of the retract, is masked from the learning. The plant's load steps there before the
    schedule has the estimate, so that error differs from object to object; learnt, it becomes
    a pulse sized for the average object that rings the loaded resonance of the others.
    """

    def __init__(
        self,
        tracking: TrackingTrial,
        cycle: Cycle,
        *,
        grip_on_bar: float,
        grip_off_bar: float,
        score: ScoreFn | None = None,
        unlearnt_seal: bool = False,
    ) -> None:
        GripDetector(grip_on_bar, grip_off_bar)  # refuses inverted thresholds now
        self.unlearnt_seal = unlearnt_seal
        self.tracking = tracking
        self.cycle = cycle
        self.grip = (grip_on_bar, grip_off_bar)
        self.score = score
        self.last: dict[str, Any] | None = None
        self.last_log: RunLog | None = None

    @property
    def index(self) -> int:
        """Trial index handed to the backend's reset (its disturbances)."""
        return self.tracking.index

    @index.setter
    def index(self, value: int) -> None:
        self.tracking.index = value

    def measure(
        self, correction: Mapping[str, Array], index: int
    ) -> tuple[TrialOutcome, dict[str, Any]]:
        """Cycle ``index`` with ``correction`` [rad]: the learning outcome (validity and mask
        from the measurements only) and the measured part of the trial record."""
        out = self.tracking(dict(correction), index)
        log = self.tracking.last_log
        assert log is not None
        grip = measure_grip(log, self.cycle, *self.grip)
        detected = [k for k in ("missed_pick", "load_lost") if np.any(log.info.get(k, 0.0) > 0)]
        deviation = "missed_pick" if "missed_pick" in detected else grip.deviation
        if deviation is None and detected:
            deviation = detected[0]
        rec = {"index": self.index, **trial_summary(log, self.cycle)}
        rec["tripped"] = bool(out.info.get("tripped", False))
        rec["detected"] = detected  # what the grip supervision noticed during the trial
        mask = out.mask
        if deviation == "missed_pick" and out.valid and mask is not None:
            # A missed pick is the pick's own tracking error: learn from phase I (up to the end
            # of the retract) and mask the rest of the cycle, which ran without the object.
            mask = _pick_only(mask, self.tracking.traj.phase("I").stop)
            valid = True
        else:
            valid = out.valid and deviation is None
        rec["measured"] = {**grip.__dict__, "deviation": deviation, "learning_valid": valid}
        rec["mass"] = mass_record(log, self.cycle)
        seal = rec["mass"].get("seal_sample")
        if self.unlearnt_seal and mask is not None and seal is not None:
            stop = self.tracking.traj.phase("retract").stop
            mask = {a: _masked(m, seal, stop) for a, m in mask.items()}
        self.last, self.last_log = rec, log
        info = {**out.info, "measured_deviation": deviation}
        # the learning sees the output relative to the mass-scheduled release pose: the serial
        # correction learns the tracking of the plan, not the per-object offset
        n = self.cycle.trajectory.n_samples
        outputs = {
            a: np.asarray(y, float) - output_window(eject_offsets(log, a, n + 1), n)
            for a, y in out.outputs.items()
        }
        return TrialOutcome(outputs, valid, mask, info, out.actuation), rec

    def run(
        self, correction: Mapping[str, Array], index: int
    ) -> tuple[TrialOutcome, dict[str, Any]]:
        """:meth:`measure`, then the score (if a judge is given) added to the record and to the
        outcome's notes (for the learning curves' per-iteration score)."""
        out, rec = self.measure(correction, index)
        scored = score_record(self.score() if self.score is not None else None)
        rec.update(scored)
        info = {**out.info, "success": scored["success"], "cause": scored["cause"]}
        return TrialOutcome(out.outputs, out.valid, out.mask, info, out.actuation), rec

    def __call__(self, correction: Mapping[str, Array], index: int) -> TrialOutcome:
        return self.run(correction, index)[0]


def run_trials(
    trial: CycleTrial,
    correction: Mapping[str, Array],
    n_trials: int,
    first_index: int,
    manifest: Path,
    on_trial: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """``n_trials`` consecutive cycles with a fixed correction, one manifest line each.

    Trial i (0-based) resets the backend with index ``first_index + i``. Trials already in
    ``manifest`` (complete lines, a torn last line is ignored) are not run again, so a killed run
    continues where it stopped without duplicates. Returns all records in order.
    """
    done = [r for r in read_manifest(manifest) if "trial" in r]
    for i, r in enumerate(done):
        if r["trial"] != i:
            raise ValueError(f"{manifest}: line {i + 1} is trial {r['trial']}, expected {i}")
    records = list(done[:n_trials])
    for i in range(len(records), n_trials):
        _, rec = trial.run(correction, first_index + i)
        rec = {"trial": i, **rec}
        append_manifest(manifest, rec)
        records.append(rec)
        if on_trial is not None:
            on_trial(rec)
    return records


def _per_axis(
    records: list[dict[str, Any]], key: str, reduce: Callable[[Any], Any]
) -> dict[str, float | None] | None:
    """``reduce`` over the records of ``record[key][axis]`` per axis (None: no records)."""
    if not records:
        return None
    vals = {a: [r[key][a] for r in records if r[key][a] is not None] for a in AXES}
    return {a: (float(reduce(v)) if v else None) for a, v in vals.items()}


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Score counts and (E) errors of trial records.

    ``successes``, ``failures`` by cause and the longest run of consecutive successes come from
    the records' score (``success``/``cause``; ``unscored`` when no judge scored a trial). The
    (E) errors [deg] are over the *successful* trials (``*_worst``, ``*_mean``; None when there
    is none) and over all trials (``*_worst_all_trials``), where a failed trial's hold error
    would dominate.
    """
    causes: dict[str, int] = {}
    run = best = 0
    for r in records:
        if r["success"]:
            run += 1
            best = max(best, run)
        else:
            run = 0
            c = "unscored" if r["success"] is None else r["cause"] or "unknown"
            causes[c] = causes.get(c, 0) + 1
    ok = [r for r in records if r["success"]]
    e, post = "eject_max_error_deg", "post_eject_max_error_deg"
    return {
        "trials": len(records),
        "successes": len(ok),
        "success_rate": len(ok) / len(records) if records else None,
        "failures": causes,
        "max_consecutive_successes": best,
        "eject_max_error_deg_worst": _per_axis(ok, e, np.nanmax),
        "eject_max_error_deg_mean": _per_axis(ok, e, np.nanmean),
        "eject_max_error_deg_worst_all_trials": _per_axis(records, e, np.nanmax),
        "post_eject_max_error_deg_worst": _per_axis(ok, post, np.nanmax),
        "post_eject_max_error_deg_worst_all_trials": _per_axis(records, post, np.nanmax),
    }


def learning_curves(history: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-iteration RMS and max error [deg] per axis of the driver's history (None if skipped)."""
    rms = {a: [h["axes"][a]["rms_deg"] if h["valid"] else None for h in history] for a in AXES}
    mx = {a: [h["axes"][a]["max_deg"] if h["valid"] else None for h in history] for a in AXES}
    return {
        "rms_error_deg": rms,
        "max_error_deg": mx,
        "valid": [bool(h["valid"]) for h in history],
        "success": [h.get("info", {}).get("success") for h in history],
        "cause": [h.get("info", {}).get("cause") for h in history],
        "measured_deviation": [h.get("info", {}).get("measured_deviation") for h in history],
        "actions": [h.get("action") for h in history],
    }


def converged(history: list[dict[str, Any]], rel: float, window: int = 3) -> bool:
    """True when over the last ``window`` valid iterations the summed RMS error improved by less
    than ``rel`` (relative) per iteration; never when ``rel`` is 0."""
    if rel <= 0:
        return False
    v = [sum(h["axes"][a]["rms_deg"] for a in AXES) for h in history if h["valid"]]
    if len(v) < window + 1:
        return False
    tail = v[-window - 1 :]
    return all(b > a * (1.0 - rel) for a, b in itertools.pairwise(tail))


def policy_factory(
    cfg: StackConfig,
    model: Any,
    fb: Any,
    cycle: Cycle,
    calibration: Mapping[str, float] | None = None,
) -> Callable[[Mapping[str, Array]], TrackingPolicy] | None:
    """``make_policy`` for :class:`TrackingTrial`: the grip-scheduled policy with
    ``mass_schedule = "measured"``, None (the planned schedule) otherwise; ``calibration``
    (``gain``, ``bias_nm``) calibrates its mass estimator."""
    ppc = cfg.pick_and_place
    if ppc.mass_schedule != "measured":
        return None
    t = cycle.trajectory
    ramp = round(ppc.grip_ramp_s / t.dt_s)
    unknown = ppc.object_mass_prior_kg is not None
    prior = ppc.object_mass_prior_kg or (0.0, max(cfg.learning.mass_max_kg, cycle.mass_kg))
    me = ppc.mass_estimation
    est_cfg = MassEstimatorConfig(
        filter_hz=me.filter_hz,
        holdoff_s=me.holdoff_s,
        torque_noise_nm=me.torque_noise_nm,
        model_rel_error=me.model_rel_error,
        process_std_kg=me.process_std_kg,
        excitation_min=me.excitation_min,
        gate_window_s=me.gate_window_s,
        dt_s=t.dt_s,
        gain=float(calibration["gain"]) if calibration else 1.0,
        bias_nm=float(calibration["bias_nm"]) if calibration else 0.0,
    )
    rate = me.rate_limit_kg_s
    eject = EjectModel(
        target_m=ppc.eject_landing_target_m,
        impulse_ns=ppc.eject_impulse_ns,
        impulse_rel_spread=ppc.eject_impulse_spread_rel,
        box_drop_m=ppc.box_drop_m,
        clearance_m=ppc.box_clearance_m,
        object_half_m=ppc.object_half_size_m,
        max_dalpha_deg=ppc.eject_max_dalpha_deg,
        radius_m=model.radius_m,
        gravity_m_s2=model.gravity_m_s2,
        place_alpha_deg=ppc.place_alpha_deg,
        place_beta_deg=ppc.place_beta_deg,
    )

    def make(correction: Mapping[str, Array]) -> TrackingPolicy:
        return GripScheduledPolicy(
            model,
            fb,
            t,
            correction,
            cycle.vacuum,
            cfg.safety.max_pressure_bar,
            load_kg=cycle.mass_kg,
            release_start=t.phase("E").start,
            grip_on_bar=ppc.grip_on_bar,
            grip_off_bar=ppc.grip_off_bar,
            ramp_steps=ramp,
            confirm_by=t.phase("adhere").stop + round(ppc.grip_timeout_s / t.dt_s),
            retract_end=t.phase("retract").stop,
            estimator=MassEstimator(model, est_cfg, prior),
            limiter=RateLimiter(rate, t.dt_s),
            use_estimate=unknown,
            eject=eject if ppc.eject_adapt else None,
        )

    return make
