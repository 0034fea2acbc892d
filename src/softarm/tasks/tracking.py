"""Closed-loop trajectory tracking at 50 Hz (paper Sec. V-A, Fig. 6 without the ILC update).

At outer step n (t_n = n·dt) the policy

1. takes the trajectory sample n (the last one after the end): set point
   :math:`(\\alpha_{SP}, \\beta_{SP})_n` [rad], stiffness :math:`\\bar p_n` [bar] and the load the
   task knows it carries, :math:`m_n` [kg] (continuous where the trajectory changes it);
2. adds the reference prefilter's offset :math:`(F SP)_n - SP_n` (zero unless
   ``feedback.prefilter`` is on; :mod:`softarm.control.prefilter`) and the serial ILC
   correction :math:`\\delta r_n` [rad] per axis to form the reference
   :math:`r_n = (F SP)_n + \\delta r_n`;
3. uses the newest *valid* measured angle; an invalid frame (``valid=False`` or NaN, or
   rejected by the supervisor) is replaced by the angle the identified model predicts from the
   last valid one and the inputs applied since (:mod:`softarm.control.predictor`; for at most
   the supervisor's hold time, ``max_coast_s``; the last valid angle where no prediction is
   possible, and then the integrators are held at their previous value for that step; a
   predicted angle stands in for the measurement, integrators included); invalid frames are
   counted in :attr:`TrackingPolicy.n_invalid`, the angle fed is logged as
   ``fed_{alpha,beta}_rad``;
4. runs :class:`~softarm.control.feedback.FeedbackController` scheduled on
   :math:`(\\bar p_n, m_n)` with the gravity feedforward
   :math:`\\Delta p_{i,ff}(\\alpha_{SP,n}, \\beta_{SP,n}, \\bar p_n, m_n)` for the gravity
   direction ``feedback.gravity_dir`` (on the set point, not the correction);
5. maps :math:`(\\bar p_n, \\Delta p_\\alpha, \\Delta p_\\beta)` by ξ with the bellows placement
   ``feedback.bellows`` to the three setpoints,
   clipped to [0, ``p_max_bar``] (logged ``clamped`` when it cut a setpoint down to the limit). A
   non-finite command is never emitted: the previous one is repeated.

The tracking error reported is :math:`e_n = SP_n - y_n` (set point minus measured angle, NaN on
invalid frames) on the 50 Hz grid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.allocation import xi
from softarm.backends.base import Backend, Command, Measurement, Vacuum
from softarm.control.feedback import FeedbackConfig, FeedbackController, LPVModelLike
from softarm.control.feedforward import feedforward_pair, static_hold_dp
from softarm.control.predictor import FramePredictor
from softarm.control.prefilter import prefilter_offsets
from softarm.control.trajectories import Trajectory, TrajectoryError
from softarm.control.trial_gain import TrialGain, TrialGainReference
from softarm.model.params import AXES
from softarm.runner import RunLog, run
from softarm.supervisor import Supervisor, SupervisorConfig

Array = NDArray[np.float64]


def _correction_arrays(correction: Mapping[str, Array] | None, n: int) -> tuple[Array, Array]:
    out = []
    for axis in AXES:
        c = np.zeros(n) if correction is None or axis not in correction else correction[axis]
        arr = np.asarray(c, dtype=float)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"correction[{axis!r}] must be {n} finite samples [rad]")
        out.append(arr)
    if correction is not None and set(correction) - set(AXES):
        raise ValueError(f"unknown correction axes {sorted(set(correction) - set(AXES))}")
    return out[0], out[1]


def start_setpoints(
    model: LPVModelLike, traj: Trajectory, feedback: FeedbackConfig | None = None
) -> Array:
    """Setpoints [bar] that hold the trajectory's first pose on the identified static model.

    ``feedback`` supplies the gravity direction and the bellows placement (default the paper's).
    """
    fb = feedback if feedback is not None else FeedbackConfig()
    dpa, dpb = static_hold_dp(
        model,
        float(traj.alpha_rad[0]),
        float(traj.beta_rad[0]),
        float(traj.pbar_bar[0]),
        float(traj.mass_kg[0]),
        gravity_dir=fb.gravity_dir,
    )
    return np.array(xi(float(traj.pbar_bar[0]), dpa, dpb, fb.bellows), dtype=float).reshape(3)


class TrackingPolicy:
    """Closed-loop policy for :func:`softarm.runner.run` (see module docstring).

    Parameters
    ----------
    model : LPVModelLike
        Identified LPV model.
    feedback : FeedbackConfig
        Controller configuration (κ, roll-off, Δp limit, period).
    trajectory : Trajectory
        Set points, p̄ schedule and mass schedule on the 50 Hz grid.
    correction : dict, optional
        Serial ILC correction ``{"alpha": δr_α, "beta": δr_β}`` [rad], one value per trajectory
        sample; missing axes are zero.
    vacuum : sequence of Vacuum, optional
        Gripper command per sample (default: OFF throughout).
    p_max_bar : float
        Upper clip of every setpoint [bar] (the safety limit).
    max_coast_s : float, optional
        Longest run of invalid frames bridged by the model's prediction [s] (default the
        supervisor's ``hold_time_s``, after which it stops the arm); 0 feeds the stale angle.
    gain_reference : TrialGainReference, optional
        The task's per-trial gain normalisation (:mod:`softarm.control.trial_gain`): the hold
        over the second half of the ``preroll`` phase sets the trial's gain ratio, which scales
        the change of the output from then on. None (or no pre-roll): off.
    """

    def __init__(
        self,
        model: LPVModelLike,
        feedback: FeedbackConfig,
        trajectory: Trajectory,
        correction: Mapping[str, Array] | None = None,
        vacuum: Sequence[Vacuum] | None = None,
        p_max_bar: float = 3.0,
        max_coast_s: float | None = None,
        gain_reference: TrialGainReference | None = None,
    ) -> None:
        n = trajectory.n_samples
        if vacuum is not None and len(vacuum) != n:
            raise ValueError(f"vacuum must have {n} entries, got {len(vacuum)}")
        self.model = model
        self.traj = trajectory
        self.controller = FeedbackController(model, feedback)
        self.corr = _correction_arrays(correction, n)
        self.pre = prefilter_offsets(model, feedback, trajectory.alpha_rad, trajectory.beta_rad)
        self.vacuum = list(vacuum) if vacuum is not None else [Vacuum.OFF] * n
        self.p_max_bar = p_max_bar
        self.state = self.controller.initial_state()
        self.started = False
        self.last_meas: tuple[float, float] | None = None
        self.last_sp = start_setpoints(model, trajectory, feedback)
        self.n_invalid = 0
        self.n_nonfinite = 0
        coast_s = SupervisorConfig().hold_time_s if max_coast_s is None else max_coast_s
        if not (math.isfinite(coast_s) and coast_s >= 0):
            raise ValueError(f"max_coast_s must be a finite number >= 0 s, got {coast_s!r}")
        self.predictor = FramePredictor(
            model, feedback, math.floor(coast_s / trajectory.dt_s + 1e-9)
        )
        self.gain = _trial_gain(gain_reference, trajectory)

    def _reference(
        self, n: int, prefilter: bool = True
    ) -> tuple[float, float, float, float, float, float]:
        t = self.traj
        k = min(n, t.n_samples - 1)
        sp_a, sp_b = float(t.alpha_rad[k]), float(t.beta_rad[k])
        pa, pb = (float(self.pre[0][k]), float(self.pre[1][k])) if prefilter else (0.0, 0.0)
        return (
            sp_a + pa + float(self.corr[0][k]),
            sp_b + pb + float(self.corr[1][k]),
            sp_a,
            sp_b,
            float(t.pbar_bar[k]),
            float(t.mass_kg[k]),
        )

    def _feedforward_mass(self, step: int, mass_kg: float) -> float:
        """Load [kg] the gravity feedforward compensates at ``step``: the scheduled one (a
        subclass may time it differently, e.g. to the release)."""
        return mass_kg

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        """Command of outer step ``step`` from the newest measurement (see module docstring)."""
        ref_a, ref_b, sp_a, sp_b, pbar, mass = self._reference(step)
        valid = bool(meas.valid) and math.isfinite(meas.alpha_rad) and math.isfinite(meas.beta_rad)
        if valid:
            self.last_meas = (float(meas.alpha_rad), float(meas.beta_rad))
        else:
            self.n_invalid += 1
        fed = self.predictor.angle(self.last_meas if valid else None, pbar, mass)
        y = (
            fed
            if fed is not None
            else self.last_meas
            if self.last_meas is not None
            else (sp_a, sp_b)
        )
        g_dir, bellows = self.controller.config.gravity_dir, self.controller.config.bellows
        m_ff = self._feedforward_mass(step, mass)
        ff = feedforward_pair(self.model, sp_b, pbar, m_ff, alpha_sp_rad=sp_a, gravity_dir=g_dir)
        if not self.started:
            hold = static_hold_dp(self.model, sp_a, sp_b, pbar, mass, gravity_dir=g_dir)
            self.state = self.controller.initial_state(
                error_rad=(ref_a - y[0], ref_b - y[1]),
                integ_bar=(hold[0] - ff[0], hold[1] - ff[1]),
            )
            self.started = True
        old = self.state
        new, dp, info = self.controller.step(old, (ref_a, ref_b), y, pbar, mass, ff)
        if fed is None:  # no new information (a stale angle): hold the integrators
            new = replace(
                new,
                alpha=replace(new.alpha, integ_bar=old.alpha.integ_bar),
                beta=replace(new.beta, integ_bar=old.beta.integ_bar),
            )
        self.state = new
        self.predictor.record((dp[0] - ff[0], dp[1] - ff[1]))
        out = dp if self.gain is None else self.gain.apply(step, (dp[0], dp[1]))
        raw = np.array(xi(pbar, out[0], out[1], bellows), dtype=float).reshape(3)
        sp = np.clip(raw, 0.0, self.p_max_bar)
        clamped = bool(np.any(raw > self.p_max_bar))
        if not np.all(np.isfinite(sp)):
            self.n_nonfinite += 1
            sp = self.last_sp
        self.last_sp = sp
        k = min(step, self.traj.n_samples - 1)
        return Command(sp, self.vacuum[k]), {
            "sp_alpha_rad": sp_a,
            "sp_beta_rad": sp_b,
            "ref_alpha_rad": ref_a,
            "ref_beta_rad": ref_b,
            "pbar_bar": pbar,
            "mass_kg": mass,
            "ff_mass_kg": m_ff,
            "dp_alpha_bar": out[0],  # the commanded Δp (the controller's, normalised)
            "dp_beta_bar": out[1],
            "dp_ctrl_alpha_bar": dp[0],
            "dp_ctrl_beta_bar": dp[1],
            "ff_alpha_bar": ff[0],
            "ff_beta_bar": ff[1],
            "integ_alpha_bar": new.alpha.integ_bar,
            "integ_beta_bar": new.beta.integ_bar,
            "frame_used": float(valid),
            "fed_alpha_rad": y[0],
            "fed_beta_rad": y[1],
            "saturated_alpha": float(info.saturated[0]),
            "saturated_beta": float(info.saturated[1]),
            "trial_gain": 1.0 if self.gain is None else self.gain.rho,
            "clamped": float(clamped),  # a setpoint cut down to p_max_bar
        }


def gain_window(traj: Trajectory) -> tuple[int, int] | None:
    """Steps ``[start, stop)`` of the gain normalisation's hold average, the second half of the
    pre-roll; the switch is at ``stop`` (None: no pre-roll of at least 4 samples)."""
    try:
        pre = traj.phase("preroll")
    except KeyError:
        return None
    if pre.stop - pre.start < 4:
        return None
    return (pre.start + pre.stop) // 2, pre.stop


def _trial_gain(ref: TrialGainReference | None, traj: Trajectory) -> TrialGain | None:
    """The trial's gain normalisation over the second half of its pre-roll (None: off)."""
    window = None if ref is None else gain_window(traj)
    if ref is None or window is None:
        return None
    return TrialGain(ref, window)


@dataclass(frozen=True)
class TrackingResult:
    """One tracking run: log, errors SP − y [rad] per axis on the 50 Hz grid, counters."""

    log: RunLog
    error_rad: dict[str, Array]
    n_invalid: int
    n_nonfinite: int

    def metrics(self, window: slice | None = None) -> dict[str, Any]:
        """RMS and maximum |error| [deg] per axis over ``window`` (default: the whole run)."""
        w = window if window is not None else slice(None)
        rms, mx = {}, {}
        for axis in AXES:
            e = np.degrees(self.error_rad[axis][w])
            e = e[np.isfinite(e)]
            rms[axis] = float(np.sqrt(np.mean(e**2))) if e.size else math.nan
            mx[axis] = float(np.max(np.abs(e))) if e.size else math.nan
        return {
            "rms_error_deg": rms,
            "max_error_deg": mx,
            "invalid_frames": self.n_invalid,
            "nonfinite_commands": self.n_nonfinite,
        }


#: the keys of :func:`command_pressures` (in a trial's outcome info and its record)
PRESSURE_KEYS = ("setpoint_max_bar", "clamped_samples", "measured_max_bar")


def command_pressures(log: RunLog) -> dict[str, Any]:
    """The commanded pressures of one run, over every row it sent (a trial's N trajectory
    samples and its last row): the highest bellows setpoint [bar gauge] and the rows at which
    the policy's clip cut a setpoint down to ``p_max_bar`` (``clamped`` in its log; None for a
    policy that logs none). A command within the pressure limits never reaches the clip. Beside
    them, the highest *measured* bellows pressure [bar gauge] over the run's outer-rate samples
    (``measured_max_bar``; NaN when none was recorded): what the bellows reached, sampled at
    the outer rate, so a peak of the 1 kHz pressure loop between two samples is not in it."""
    sp = np.asarray(log.command.get("p_sp_bar", np.zeros((0, 3))), dtype=float)
    meas = np.asarray(log.measured.get("p_bar", np.zeros((0, 3))), dtype=float)
    cut = log.info.get("clamped")
    finite = meas[np.isfinite(meas)]
    return {
        "setpoint_max_bar": float(np.max(sp)) if sp.size else math.nan,
        "clamped_samples": None if cut is None else int(np.sum(np.asarray(cut) > 0.5)),
        "measured_max_bar": float(np.max(finite)) if finite.size else math.nan,
    }


def tracking_errors(log: RunLog) -> dict[str, Array]:
    """SP − measured angle [rad] per axis from a tracking log (NaN on invalid frames)."""
    valid = log.measured["valid"] > 0.5
    out: dict[str, Array] = {}
    for axis in AXES:
        y = np.where(valid, log.measured[f"{axis}_rad"], np.nan)
        out[axis] = log.info[f"sp_{axis}_rad"] - y
    return out


def check_sample_time(backend: Backend, trajectory: Trajectory, feedback: FeedbackConfig) -> None:
    """Refuse a trajectory or controller whose sample time is not the backend's outer period.

    One sample per outer step is the contract: a trajectory built at another rate would play back
    faster or slower than planned, and a controller discretised at another period is wrong.

    Raises
    ------
    TrajectoryError
        Naming both periods and ``timing.outer_rate_hz``.
    """
    clock = backend.clock
    for what, dt in (
        ("trajectory", trajectory.dt_s),
        ("controller (feedback.dt_s)", feedback.dt_s),
    ):
        if not math.isclose(dt, clock.outer_dt, rel_tol=1e-9):
            raise TrajectoryError(
                f"{what} sample time {dt:g} s is not the backend's outer period "
                f"{clock.outer_dt:g} s (timing.outer_rate_hz={clock.outer_rate_hz}); build it "
                "with dt_s = timing.outer_dt_s"
            )


def run_tracking(
    backend: Backend,
    model: LPVModelLike,
    feedback: FeedbackConfig,
    trajectory: Trajectory,
    correction: Mapping[str, Array] | None = None,
    *,
    vacuum: Sequence[Vacuum] | None = None,
    settle_s: float = 2.0,
    p_max_bar: float = 3.0,
    observer: Any = None,
    initial_setpoints_bar: Array | None = None,
    preroll_s: float = 1.0,
    supervisor: Supervisor | None = None,
) -> TrackingResult:
    """Track ``trajectory`` on ``backend`` (one sample per outer step) and return the result.

    The backend is reset to the setpoints that hold the first pose on the identified static
    model (:func:`start_setpoints`) and settles ``settle_s`` [s] open loop. Then the controller
    holds the first pose for ``preroll_s`` [s] in closed loop (removing the static model error
    and part of the viscoelastic drift, as an operator would before a move) before step 0 of the
    trajectory. The returned log and errors start at step 0 (the pre-roll is cut off).

    Every run is supervised (:mod:`softarm.supervisor`): without ``supervisor`` a default one
    with ``p_max_bar`` as the pressure limit watches the motion capture and the limits.
    """
    check_sample_time(backend, trajectory, feedback)
    n_pre = round(preroll_s / trajectory.dt_s)
    full, corr, vac = trajectory, correction, vacuum
    if n_pre > 0:
        full = prepend_hold(trajectory, n_pre)
        if correction is not None:
            corr = {
                k: np.concatenate([np.zeros(n_pre), np.asarray(v, float)])
                for k, v in correction.items()
            }
        if vacuum is not None:
            vac = [vacuum[0]] * n_pre + list(vacuum)
    policy = TrackingPolicy(model, feedback, full, corr, vac, p_max_bar)
    sp0 = (
        start_setpoints(model, full, feedback)
        if initial_setpoints_bar is None
        else initial_setpoints_bar
    )
    sup = supervisor or Supervisor(
        SupervisorConfig(max_pressure_bar=p_max_bar, outer_dt_s=trajectory.dt_s)
    )
    log = run(
        backend, policy, full.n_samples, sp0, settle_s=settle_s, observer=observer, supervisor=sup
    )
    log = log.tail(n_pre)
    n_invalid = int(np.sum(log.measured["valid"] < 0.5))  # after the pre-roll
    return TrackingResult(log, tracking_errors(log), n_invalid, policy.n_nonfinite)


def prepend_hold(trajectory: Trajectory, n: int) -> Trajectory:
    """``trajectory`` preceded by ``n`` samples holding its first sample (phases shifted)."""
    t = trajectory

    def pre(x: Array) -> Array:
        return np.concatenate([np.full(n, float(x[0])), np.asarray(x, dtype=float)])

    phases = tuple(replace(p, start=p.start + n, stop=p.stop + n) for p in t.phases)
    return Trajectory(
        t.dt_s, pre(t.alpha_rad), pre(t.beta_rad), pre(t.pbar_bar), pre(t.mass_kg), phases
    )
