r"""Serial norm-optimal ILC on the tracking loop (paper Sec. V-B, VI-A): model, certificate, trials.

Lifted model
------------
The learning sees the closed loop from the reference :math:`r = SP + \delta r` to the measured
angle. Its nominal model per axis is the realised closed loop
(:func:`softarm.control.closed_loop.realised_closed_loop`) of the *identified* LPV model at
:math:`\bar p` in the middle of the identified range (1.10 bar for the paper's 1.0–1.2 bar),
m = 0, with the loop delay D = round(τ f_outer) of the model's transport delay τ (plus a stated
measurement latency), exactly (ZOH) discretised at the outer rate (50 Hz), α and β
decoupled. It is lifted with the one-sample shift of :mod:`softarm.ilc.lifted`: the correction
samples :math:`\delta r_0..\delta r_{N-1}` of an N-sample trajectory act on the measured
:math:`y_1..y_N`, so a trial runs N + 1 outer steps (the last set point is held).

Certificate
-----------
:math:`\rho` and :math:`\sigma_{\max}` of :math:`Q - L P_t` (:mod:`softarm.ilc.certificate`) for
true plants :math:`P_t` over (i) the LPV grid: p̄ at 5 points of the identified range × m ∈
{0, m_max/3, 2 m_max/3, m_max}, each with the controller scheduled on (p̄, m), with loop delays
D − s … D + s + 1 samples (s = ⌈2σ_τ/dt⌉, at least 1 with a transport delay, 0 without: the
uncertainty of τ, and one more sample of measurement latency); (ii) the identified model's
uncertainty: every corner of (η, T, d, k) ± kσ (polynomial prediction std,
:meth:`LPVModel.param_std`) at p̄ ∈ {lo, mid-range, hi} and m ∈ {0, m_max} with the controller on
the *nominal* parameters, at the delay D. The predicted converged
error is :math:`e^* = y_{SP} - d - P_t u^*` with :math:`d = P_t [SP_0..SP_{N-1}]`.

This module never sees the twin: trials run on any backend through ``reset`` (the CLI passes the
simulated arm's ``reset(..., trial=j, keep_state=True)``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Backend, Measurement, Vacuum
from softarm.config import Learning, StackConfig
from softarm.control import trajectories as tr
from softarm.control.closed_loop import (
    DiscreteClosedLoop,
    nominal_pbar_bar,
    realised_closed_loop,
)
from softarm.control.feedback import (
    FeedbackConfig,
    LPVModelLike,
    controller_matrices,
    scheduled_gains,
)
from softarm.control.prefilter import prefilter_offset
from softarm.control.stiffness_path import StiffnessPath, apply_path, return_alone
from softarm.control.trial_gain import TrialGainReference, reference_for
from softarm.control.tuning import transport_delay_s
from softarm.ilc import (
    AxisProblem,
    Certificate,
    DiscreteSISO,
    ILCSolver,
    ILCWeights,
    NormOptimalILC,
    PlantCertificate,
    StructuredNormOptimalILC,
    TrialOutcome,
    certify_plant,
    input_window,
    lifted_matrix,
    markov_parameters,
    output_window,
)
from softarm.ilc.constrained import (
    ActuationLimits,
    ConstrainedNormOptimalILC,
    LoopModel,
    projected_certificate,
)
from softarm.ilc.constrained_rows import GainScaling
from softarm.ilc.dropout import KickModel
from softarm.model.params import AXES, AxisParams
from softarm.model.valve_rates import ValveRates
from softarm.runner import RunLog, run
from softarm.supervisor import Supervisor, SupervisorConfig
from softarm.tasks.cycle import approach_range, cycle_timing, object_mass_kg
from softarm.tasks.speed_weights import speed_weights
from softarm.tasks.tracking import (
    PRESSURE_KEYS,
    TrackingPolicy,
    check_sample_time,
    command_pressures,
    gain_window,
    start_setpoints,
)

Array = NDArray[np.float64]
TASKS = ("carry", "return", "pick")
# Paper Sec. V-B / VI-A, experimental values on the real arm.
PAPER = {
    "carry": {
        "iteration": 24,
        "rms_error_deg": {"alpha": [3.3, 0.32]},
        "max_error_deg": {"alpha": [18.9, 1.4]},
    },
    "pick": {"iteration": 25, "max_error_deg": {"alpha": [5.5, 1.4], "beta": [4.2, 0.9]}},
    "return": {"note": "paper: similar improvements without load (no numbers given)"},
}
ResetFn = Callable[[Array, float, int], Measurement]
PARAMS = ("eta", "T", "d", "k")


# --- task and lifted model ----------------------------------------------------------------------
def task_trajectory(
    task: str, model: LPVModelLike, cfg: StackConfig
) -> tuple[tr.Trajectory, float]:
    """Trajectory of ``task`` and the load [kg] mounted during it.

    The phases are those of the pick-and-place cycle (:mod:`softarm.tasks.cycle`, config
    ``pick_and_place``: locations, durations × ``time_scale``, lift). ``carry``: the paper's phase
    II with the object mass mounted and scheduled (and the carry part of
    ``pick_and_place.stiffness_path_bar``, :mod:`softarm.control.stiffness_path`);
    ``return``: phase III without load; ``pick``:
    phase I, the axial approach — p̄ ramps over the model's range, low → high (1.0 → 1.2 bar on
    the paper's arm: R 347.9 → 353.9 mm) at held angles, dwell, ramp back, then
    ``learning.pick_hold_after_s`` of hold; no object, so the scheduled load stays 0. Every task
    starts with a *pre-roll* of
    ``learning.preroll_s`` holding the start pose under feedback, so the task begins from the
    pose the controller holds (as on the arm between repetitions); the pre-roll samples are
    masked (no error weight, not in the metrics) — see :func:`preroll_samples`.
    """
    hold_after = cfg.experiments.tracking.hold_after_s
    lo, hi = model.pbar_range_bar
    dt = cfg.timing.outer_dt_s
    pp, tm = cfg.pick_and_place, cycle_timing(cfg.pick_and_place, dt)
    ends = {
        "alpha_start_deg": pp.pick_alpha_deg,
        "alpha_end_deg": pp.place_alpha_deg,
        "beta_start_deg": pp.pick_beta_deg,
        "beta_end_deg": pp.place_beta_deg,
    }
    if task == "carry":
        m = object_mass_kg(cfg)
        traj = tr.carry(
            **ends,
            duration_s=tm.carry_s,
            lift_deg=pp.lift_deg,
            lift_peak=pp.lift_peak,
            load_kg=m,
            hold_after_s=hold_after,
            pbar_bar=lo,
            dt_s=dt,
        )
        traj = apply_path(traj, StiffnessPath.from_vector(pp.stiffness_path_bar), (lo, hi))
    elif task == "return":
        m = 0.0
        back = {
            "alpha_start_deg": pp.place_alpha_deg,
            "alpha_end_deg": pp.pick_alpha_deg,
            "beta_start_deg": pp.place_beta_deg,
            "beta_end_deg": pp.pick_beta_deg,
        }
        traj = tr.return_move(
            **back, duration_s=tm.return_s, hold_after_s=hold_after, pbar_bar=lo, dt_s=dt
        )
        traj = return_alone(
            traj,
            float(pp.stiffness_path_bar[2]),
            (lo, hi),
            pp.return_stiffness_shape,
            fall_samples=round(tm.return_hold_s / dt),
        )
    elif task == "pick":
        m = 0.0
        p = tr.pick(
            pp.pick_alpha_deg,
            pp.pick_beta_deg,
            pbar_low_bar=lo,
            pbar_high_bar=approach_range(pp, (lo, hi))[1],
            ramp_s=tm.pick_ramp_s,
            dwell_s=tm.pick_dwell_s,
            load_kg=0.0,
            hold_before_s=tm.pick_hold_s,
            dt_s=dt,
        )
        a0, b0 = math.degrees(p.alpha_rad[-1]), math.degrees(p.beta_rad[-1])
        tail = tr.hold(cfg.learning.pick_hold_after_s, a0, b0, lo, 0.0, name="hold_after", dt_s=dt)
        traj = tr.concatenate([p, tail])
    else:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    pre = cfg.learning.preroll_s
    if pre > 0:
        a0, b0 = math.degrees(traj.alpha_rad[0]), math.degrees(traj.beta_rad[0])
        p0, m0 = float(traj.pbar_bar[0]), float(traj.mass_kg[0])
        head = tr.hold(pre, a0, b0, p0, m0, name="preroll", dt_s=dt)
        traj = tr.concatenate([head, traj])
    return traj, m


def preroll_samples(traj: tr.Trajectory) -> int:
    """Samples of the ``preroll`` phase (0 without one): excluded from learning and metrics."""
    try:
        return traj.phase("preroll").stop
    except KeyError:
        return 0


def to_siso(cl: DiscreteClosedLoop, label: str = "") -> DiscreteSISO:
    """The closed loop (r → y) as a :class:`DiscreteSISO` for lifting."""
    return DiscreteSISO(cl.A, cl.B, cl.C, float(cl.D[0, 0]), cl.dt_s, label)


def loop_delay_samples(model: LPVModelLike, fb: FeedbackConfig, latency_samples: int = 0) -> int:
    """Delay of the learning's loop [outer samples]: round(τ / dt) of the model's transport delay
    plus the measurement latency ``latency_samples``."""
    return round(transport_delay_s(model) / fb.dt_s) + latency_samples


def delay_spread_samples(model: LPVModelLike, fb: FeedbackConfig) -> int:
    """± samples of the certificate's delay set: ⌈2 σ_τ / dt⌉ (σ_τ the identified std of τ),
    at least 1 when the model has a transport delay (its rounding to whole samples); 0 without
    one (the set is then the previous 0 and 1 sample of measurement latency)."""
    if transport_delay_s(model) <= 0.0:
        return 0
    std = float(getattr(model, "transport_delay_std_s", 0.0) or 0.0)
    return max(1, math.ceil(2.0 * std / fb.dt_s - 1e-9))


def nominal_systems(
    model: LPVModelLike, fb: FeedbackConfig, latency_samples: int = 0
) -> dict[str, DiscreteSISO]:
    """Nominal closed loop per axis: realised, p̄ mid-range, m = 0, the loop delay of
    :func:`loop_delay_samples`, ZOH at the outer rate."""
    p, d = nominal_pbar_bar(model), loop_delay_samples(model, fb, latency_samples)
    return {a: to_siso(realised_closed_loop(model, fb, a, p, 0.0, d), f"{a} nominal") for a in AXES}


def kick_model(model: LPVModelLike, fb: FeedbackConfig, n: int) -> KickModel:
    """What the driver's lost-frame guard predicts kicks with
    (:mod:`softarm.ilc.dropout`): the Markov parameters of :func:`nominal_systems` over the
    horizon ``n`` per axis, and the certificate's extra delay (up to
    :func:`delay_spread_samples` + 1 samples beyond the nominal loop delay)."""
    h = {a: markov_parameters(s, n) for a, s in nominal_systems(model, fb).items()}
    return KickModel(h, delay_spread_samples(model, fb) + 1)


def lifted_reference(
    traj: tr.Trajectory,
    axis: str,
    model: LPVModelLike | None = None,
    fb: FeedbackConfig | None = None,
) -> tuple[Array, Array]:
    """(output window SP_1..SP_N, input window r_0..r_{N-1}) [rad] of ``axis``.

    The input is what the loop is given without correction: the set point, or with ``fb``'s
    reference prefilter on, the prefiltered set point F SP (:mod:`softarm.control.prefilter`).
    """
    sp = np.asarray(getattr(traj, f"{axis}_rad"), dtype=float)
    n = sp.size
    ext = np.append(sp, sp[-1])  # the last set point is held for the extra step
    r = sp
    if model is not None and fb is not None:
        r = sp + prefilter_offset(model, fb, sp, axis)  # type: ignore[arg-type]
    return output_window(ext, n), input_window(np.append(r, sp[-1]), n)


def make_weights(
    n: int,
    dt_s: float,
    settings: Learning,
    w_e: Array | float | None = None,
    w_du: Array | float | None = None,
    w_udot: Array | float | None = None,
) -> ILCWeights:
    r"""Weights for horizon ``n``: the config's scalars unless arrays/matrices are given.

    Units: :math:`W_e, W_{\Delta u}` [1/rad²], :math:`W_{\dot u}` [s²/rad²]. Any of them may be a
    length-n diagonal (time-varying) or an n × n symmetric matrix.
    """
    return ILCWeights.create(
        n,
        dt_s,
        settings.w_e if w_e is None else w_e,
        settings.w_du if w_du is None else w_du,
        settings.w_udot if w_udot is None else w_udot,
    )


def make_solver(sys: DiscreteSISO, weights: ILCWeights, kind: str = "dense") -> ILCSolver:
    """Dense (Cholesky once) or structured (banded KKT, LU once) solver; both are equal."""
    if kind == "dense":
        return NormOptimalILC.from_system(sys, weights)
    if kind == "structured":
        return StructuredNormOptimalILC(sys, weights)
    raise ValueError(f"solver must be 'dense' or 'structured', got {kind!r}")


# --- certificate --------------------------------------------------------------------------------
class _PerturbedModel:
    """The identified model with (η, T, d, k) of every axis scaled by fixed factors."""

    def __init__(self, model: LPVModelLike, factors: Mapping[str, float]) -> None:
        self._m = model
        self._f = dict(factors)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._m, name)

    def axis_params(self, axis: str, pbar_bar: float) -> AxisParams:
        p = self._m.axis_params(axis, pbar_bar)  # type: ignore[arg-type]
        return AxisParams(**{k: getattr(p, k) * self._f.get(k, 1.0) for k in PARAMS})


def true_closed_loop(
    plant_model: LPVModelLike,
    ctrl_model: LPVModelLike,
    fb: FeedbackConfig,
    axis: str,
    pbar_bar: float,
    mass_kg: float,
    delay: int = 0,
    label: str = "",
    fraction_s: float = 0.0,
) -> DiscreteSISO:
    """Closed loop of the plant ``plant_model`` with the controller designed on ``ctrl_model``
    (:func:`~softarm.control.closed_loop.realised_closed_loop` with a separate controller model),
    measurement delay ``delay`` samples + ``fraction_s`` [s].
    """
    cl = realised_closed_loop(
        plant_model,
        fb,
        axis,  # type: ignore[arg-type]
        pbar_bar,
        mass_kg,
        delay,
        controller_model=ctrl_model,  # type: ignore[arg-type]
        fraction_s=fraction_s,
    )
    return to_siso(cl, label)


def certificate_delays(
    model: LPVModelLike, fb: FeedbackConfig, settings: Learning, latency_samples: int = 0
) -> list[tuple[int, float]]:
    """Measurement delays (whole samples, fraction [s]) of the certified plant set.

    ``whole_sample``: D − s … D + s + 1 samples (:func:`delay_spread_samples`; the + 1 is the
    latency rounded up). ``fractional``: D − s … D + s samples, each plus the latency
    τ_m = ``fb.measurement_delay_s`` × {0, 1, 2} discretised exactly (modified z-transform,
    :func:`~softarm.control.closed_loop.plant_with_delay`): the stated latency, none, and twice
    it, instead of a whole 20 ms sample for 5 ms.
    """
    d0, spread = loop_delay_samples(model, fb, latency_samples), delay_spread_samples(model, fb)
    if settings.certificate_latency == "whole_sample":
        return [(d, 0.0) for d in sorted({max(0, d0 + k) for k in range(-spread, spread + 2)})]
    out: set[tuple[int, float]] = set()
    for k in range(-spread, spread + 1):
        for f in (0.0, fb.measurement_delay_s, 2.0 * fb.measurement_delay_s):
            whole, frac = divmod(max(0, d0 + k) * fb.dt_s + f, fb.dt_s)
            if frac > fb.dt_s * (1.0 - 1e-9):  # float divmod at a whole sample
                whole, frac = whole + 1.0, 0.0
            out.add((round(whole), float(frac) if frac > 1e-12 else 0.0))
    return sorted(out)


def certificate_plants(
    model: LPVModelLike, fb: FeedbackConfig, axis: str, settings: Learning, latency_samples: int = 0
) -> dict[str, DiscreteSISO]:
    """The set of true closed loops the certificate covers (see module docstring)."""
    lo, hi = model.pbar_range_bar
    mmax = settings.mass_max_kg
    masses = sorted({0.0, mmax / 3, 2 * mmax / 3, mmax})
    d0 = loop_delay_samples(model, fb, latency_samples)
    delays = certificate_delays(model, fb, settings, latency_samples)
    out: dict[str, DiscreteSISO] = {}
    for p in np.linspace(lo, hi, 5):
        for m in masses:
            for d, frac in delays:
                lab = f"grid p={p:.3f}bar m={m:.2f}kg delay={d}"
                lab += f"+{1e3 * frac:g}ms" if frac else ""
                out[lab] = true_closed_loop(model, model, fb, axis, float(p), m, d, lab, frac)
    k = settings.uncertainty_sigmas
    std = getattr(model, "param_std", None)
    if k <= 0 or std is None:
        return out
    for p in sorted({lo, nominal_pbar_bar(model), hi}):
        nom, sd = model.axis_params(axis, p), std(axis, p)  # type: ignore[arg-type]
        rel = {n: getattr(sd, n) / getattr(nom, n) for n in PARAMS}
        rel = {n: (v if math.isfinite(v) else 0.0) for n, v in rel.items()}
        if not any(rel.values()):
            continue
        for signs in itertools.product((-1.0, 1.0), repeat=len(PARAMS)):
            f = {n: max(1.0 + s * k * rel[n], 0.05) for n, s in zip(PARAMS, signs, strict=True)}
            tag = "".join("+" if s > 0 else "-" for s in signs)
            for m in (0.0, mmax):
                lab = f"uncertainty p={p:.3f}bar m={m:.2f}kg {k:g}sigma {tag}"
                out[lab] = true_closed_loop(
                    _PerturbedModel(model, f), model, fb, axis, p, m, d0, lab
                )
    return out


def certify_axis(
    solver: NormOptimalILC,
    plants: Mapping[str, DiscreteSISO],
    reference: tuple[Array, Array],
) -> Certificate:
    """Certificate of one axis' law over ``plants`` with the predicted converged errors."""
    Q, L = solver.learning_matrices()
    r_out, r_in = reference
    n = solver.n
    certs: list[PlantCertificate] = []
    for label, sys in plants.items():
        P = lifted_matrix(sys, n)
        # The loop starts at rest at SP_0 and has unit DC gain (integral action): in deviations
        # from SP_0 the free response is zero, so d = SP_0 + P (SP_in - SP_0).
        d = r_in[0] + P @ (r_in - r_in[0])
        certs.append(certify_plant(Q, L, P, label, r_out, d))
    return Certificate(tuple(certs))


def certificate_summary(
    certs: Mapping[str, Certificate], nominal: str, correction_bound_deg: float | None = None
) -> dict[str, Any]:
    """Worst ρ, σ_max and predicted converged RMS/max error [deg] per axis (JSON-ready).

    With ``correction_bound_deg``, also the largest predicted converged correction
    max |u*| [deg] over the plants and ``within_correction_bound``: a fixed point beyond the
    driver's clamp cannot be reached, so learning would stall there although ρ < 1.
    """

    def err(p: PlantCertificate) -> dict[str, float | None]:
        if p.e_star is None:
            return {"rms_deg": None, "max_deg": None}
        e = np.degrees(p.e_star)
        return {"rms_deg": float(np.sqrt(np.mean(e**2))), "max_deg": float(np.max(np.abs(e)))}

    out: dict[str, Any] = {"spectral_radius": {}, "sigma_max": {}, "predicted_converged_error": {}}
    for axis, c in certs.items():
        nom = next(p for p in c.plants if p.label.startswith(nominal))
        worst = [err(p) for p in c.plants if p.e_star is not None]
        out["spectral_radius"][axis] = c.rho_max
        out["sigma_max"][axis] = c.sigma_max
        out["predicted_converged_error"][axis] = {
            "nominal_plant": err(nom),
            "worst_rms_deg": max((w["rms_deg"] or 0.0) for w in worst) if worst else None,
            "worst_max_deg": max((w["max_deg"] or 0.0) for w in worst) if worst else None,
        }
        out.setdefault("worst_plant", {})[axis] = c.worst.label
        out.setdefault("n_plants", {})[axis] = len(c.plants)
    out["converges"] = all(c.converges for c in certs.values())
    out["monotone"] = all(c.monotone for c in certs.values())
    if correction_bound_deg is not None:
        u_max = {
            a: max((float(np.max(np.abs(np.degrees(p.u_star)))) for p in c.plants
                    if p.u_star is not None), default=0.0)
            for a, c in certs.items()
        }  # fmt: skip
        out["predicted_max_correction_deg"] = u_max
        out["correction_bound_deg"] = correction_bound_deg
        out["within_correction_bound"] = all(v <= correction_bound_deg for v in u_max.values())
    return out


# --- trials -------------------------------------------------------------------------------------
@dataclass
class TrialRecord:
    """Signals of one trial on the lifted grid (k = 1..N) [rad, bar, s]."""

    index: int
    time_s: list[float]
    setpoint: dict[str, list[float]]
    measured: dict[str, list[float]]
    pbar_bar: list[float]
    truth_radius_m: list[float] | None


class TrackingTrial:
    """Trial function for :class:`softarm.ilc.LearningDriver`: one closed-loop run per call.

    Each call ``trial(correction, index)`` resets the backend with
    ``reset(setpoints, settle_s, index)`` (the driver hands the index), runs N + 1 outer steps of
    :class:`~softarm.tasks.tracking.TrackingPolicy` with the correction and returns the measured
    angles y_1..y_N; ``vacuum`` is the gripper command per trajectory sample (default OFF);
    ``make_policy(correction)`` replaces the default :class:`TrackingPolicy` (e.g. a policy that
    schedules the load from the measured grip).
    Samples with an invalid or non-finite frame, and the pre-roll, are masked
    (give the driver ``max_masked_fraction`` above the pre-roll fraction); the trial is invalid
    when the backend tripped (protective stop) or a non-finite command was replaced. The
    outcome carries the commanded Δp [bar] at samples 0..N-1 (``actuation``, for the
    constrained update), with ``control.trial_gain_max_rel`` the controller's output before the
    normalisation; :attr:`index` is the index of the last call.
    """

    def __init__(
        self,
        backend: Backend,
        model: LPVModelLike,
        feedback: FeedbackConfig,
        trajectory: tr.Trajectory,
        *,
        settle_s: float,
        p_max_bar: float,
        reset: ResetFn | None = None,
        observer: Callable[[], dict[str, float]] | None = None,
        on_trial: Callable[[TrialRecord], None] | None = None,
        vacuum: Sequence[Vacuum] | None = None,
        make_policy: Callable[[Mapping[str, Array]], TrackingPolicy] | None = None,
        gain_reference: TrialGainReference | None = None,
    ) -> None:
        check_sample_time(backend, trajectory, feedback)
        self.backend = backend
        self.vacuum = vacuum
        self.make_policy = make_policy
        self.model = model
        self.fb = feedback
        self.traj = trajectory
        self.settle_s = settle_s
        self.p_max_bar = p_max_bar
        self._reset = reset
        self.observer = observer
        self.on_trial = on_trial
        self.index = 0
        self.last_log: RunLog | None = None
        self.gain_reference = gain_reference
        if gain_reference is None:
            self.gain_reference = reference_for(feedback.trial_gain_max_rel)

    def __call__(self, correction: Mapping[str, Array], index: int) -> TrialOutcome:
        self.index = index
        n = self.traj.n_samples
        if self.make_policy is not None:
            policy = self.make_policy(correction)
        else:
            policy = TrackingPolicy(
                self.model,
                self.fb,
                self.traj,
                correction,
                self.vacuum,
                self.p_max_bar,
                gain_reference=self.gain_reference,
            )
        sp0 = start_setpoints(self.model, self.traj, self.fb)
        if self._reset is None:
            reset = None
        else:
            fn, idx = self._reset, self.index

            def reset() -> Measurement:
                return fn(sp0, self.settle_s, idx)

        sup = Supervisor(
            SupervisorConfig(max_pressure_bar=self.p_max_bar, outer_dt_s=self.traj.dt_s)
        )
        log = run(
            self.backend,
            policy,
            n + 1,
            sp0,
            self.settle_s,
            self.observer,
            reset=reset,
            supervisor=sup,
        )
        self.last_log = log
        ok = log.measured["valid"] > 0.5
        ok[: preroll_samples(self.traj)] = False  # pre-roll: no learning signal, no metrics
        outputs: dict[str, Array] = {}
        mask: dict[str, NDArray[np.bool_]] = {}
        for a in AXES:
            y = log.measured[f"{a}_rad"]
            good = ok & np.isfinite(y)
            outputs[a] = output_window(np.where(good, y, 0.0), n)
            mask[a] = output_window(good.astype(float), n) > 0.5
        tripped = bool(np.any(log.measured["tripped"] > 0.5)) or log.stopped
        valid = not tripped and policy.n_nonfinite == 0
        info = {
            "trial_index": self.index,
            "tripped": tripped,
            "nonfinite_commands": policy.n_nonfinite,
            "invalid_frames": policy.n_invalid,
            **command_pressures(log),  # highest setpoint [bar], rows the clip cut
        }
        if self.on_trial is not None:
            truth = log.truth.get("radius_m")
            self.on_trial(
                TrialRecord(
                    self.index,
                    output_window(log.time_s, n).tolist(),
                    {a: lifted_reference(self.traj, a)[0].tolist() for a in AXES},
                    {a: np.where(mask[a], outputs[a], np.nan).tolist() for a in AXES},
                    output_window(log.info["pbar_bar"], n).tolist(),
                    None if truth is None else output_window(truth, n).tolist(),
                )
            )
        # with the gain normalisation the limits' rows predict the controller's output and
        # hold for every normalised command (actuation_limits); else it is the command itself
        key = "dp_ctrl_{}_bar" if self.gain_reference is not None else "dp_{}_bar"
        actuation: dict[str, Array] = {a: input_window(log.info[key.format(a)], n) for a in AXES}
        fed: dict[str, Array] = {a: output_window(log.info[f"fed_{a}_rad"], n) for a in AXES}
        return TrialOutcome(outputs, valid, mask, info, actuation, fed=fed, command_fault=tripped)


def repeat_floor(
    trial: TrackingTrial, correction: Mapping[str, Array], repeats: int, first_index: int
) -> dict[str, Any]:
    r"""Non-repetitive floor: the same command ``repeats`` times (trial indices from
    ``first_index``, each with its own disturbances).

    Floor per axis :math:`= \sqrt{\tfrac1N \sum_k s_k^2}`, :math:`s_k` the sample standard
    deviation (ddof = 1) of :math:`y_k` across the repeats (masked samples excluded) [deg]: the RMS
    over time of the trial-to-trial spread. Also returns the RMS/max error of each repeat [deg].
    """
    ys: dict[str, list[Array]] = {a: [] for a in AXES}
    per: dict[str, dict[str, list[float]]] = {"rms_error_deg": {}, "max_error_deg": {}}
    refs = {a: lifted_reference(trial.traj, a)[0] for a in AXES}
    pressure: list[dict[str, Any]] = []
    for j in range(repeats):
        out = trial(correction, first_index + j)
        pressure.append({k: out.info.get(k) for k in PRESSURE_KEYS})
        for a in AXES:
            assert out.mask is not None
            y = np.where(np.asarray(out.mask[a]), np.asarray(out.outputs[a], dtype=float), np.nan)
            ys[a].append(y)
            e = np.degrees(refs[a] - y)
            e = e[np.isfinite(e)]
            per["rms_error_deg"].setdefault(a, []).append(float(np.sqrt(np.mean(e**2))))
            per["max_error_deg"].setdefault(a, []).append(float(np.max(np.abs(e))))
    floor = {}
    for a in AXES:
        Y = np.degrees(np.vstack(ys[a]))
        cols = np.sum(np.isfinite(Y), axis=0) >= 2  # masked (pre-roll, dropouts) excluded
        s = np.nanstd(Y[:, cols], axis=0, ddof=1)
        floor[a] = float(np.sqrt(np.mean(s**2)))
    return {
        "floor_deg": floor, "repeats": per, "first_trial_index": first_index,
        "repeat_pressure": pressure,
    }  # fmt: skip


# --- the learning problem -----------------------------------------------------------------------
@dataclass
class ILCProblem:
    """Per-axis lifted problems of a trajectory and their certificate.

    Attributes
    ----------
    axes : dict
        :class:`~softarm.ilc.AxisProblem` per axis (reference SP_1..SP_N [rad], solver).
    certificates : dict
        :class:`~softarm.ilc.Certificate` per axis over :func:`certificate_plants`.
    summary : dict
        :func:`certificate_summary` (JSON-ready; ``converges`` says whether learning may run);
        with constraints also ``constrained`` (:func:`constrained_certificate`).
    constrained : ConstrainedNormOptimalILC or None
        The constrained update (``learning.constraints``), handed to the driver.
    """

    axes: dict[str, AxisProblem]
    certificates: dict[str, Certificate]
    summary: dict[str, Any]
    constrained: ConstrainedNormOptimalILC | None = None


def ilc_problem(
    model: LPVModelLike,
    fb: FeedbackConfig,
    traj: tr.Trajectory,
    settings: Learning,
    w_e: Array | float | None = None,
    w_du: Array | float | None = None,
    p_max_bar: float | None = None,
    robust: bool = True,
    *,
    valve: ValveRates | None = None,
) -> ILCProblem:
    r"""The norm-optimal learning problem of ``traj`` per axis, certified over the plant set.

    The nominal lifted model is :func:`nominal_systems`; the weights are the config's unless
    ``w_e``/``w_du`` are given (:func:`make_weights`); the certificate uses the dense law
    (the structured solver gives the same update and is used when ``settings.solver`` says so).
    With ``settings.constraints`` and a bellows limit ``p_max_bar`` [bar] the problem also holds
    the constrained update (:func:`constrained_update`) and its certificate. When the
    certificate converges but is not monotone (ρ < 1 ≤ σ_max on a plant),
    :func:`robust_problem` raises :math:`W_{\Delta u}` until it is monotone (``robust=False``
    skips that); a law that does not converge is left for the caller to refuse. ``valve``:
    identified rate limits of the constrained update (:func:`actuation_limits`).
    """
    n = traj.n_samples
    if w_e is None:  # None unless learning.w_e_speed_emphasis > 1
        w_e = speed_weights([lifted_reference(traj, a)[0] for a in AXES], traj.dt_s, settings)
    delay = loop_delay_samples(model, fb)
    if delay + delay_spread_samples(model, fb) + 1 >= n:
        raise ValueError(
            f"the loop delay of {delay} samples (transport delay "
            f"{transport_delay_s(model):g} s) leaves nothing to learn in {n} samples: lengthen "
            "the task (e.g. learning.preroll_s or experiments.tracking.hold_after_s)"
        )
    nominal = nominal_systems(model, fb)
    axes: dict[str, AxisProblem] = {}
    certs: dict[str, Certificate] = {}
    for a in AXES:
        w = make_weights(n, fb.dt_s, settings, w_e=w_e, w_du=w_du)
        ref = lifted_reference(traj, a, model, fb)
        dense = make_solver(nominal[a], w, "dense")
        plants = {"nominal": nominal[a], **certificate_plants(model, fb, a, settings)}
        certs[a] = certify_axis(dense, plants, ref)  # type: ignore[arg-type]
        solver = (
            dense if settings.solver == "dense" else make_solver(nominal[a], w, settings.solver)
        )
        axes[a] = AxisProblem(ref[0], solver)
    summary = certificate_summary(certs, "nominal", settings.correction_bound_deg)
    # a convergent but non-monotone law is made more robust; a non-convergent one is refused
    # by the caller as before (the user changes the weights or overrides)
    robustify = summary["converges"] and not summary["monotone"]
    if robust and robustify and settings.robust_du_max_factor > 1:
        return robust_problem(model, fb, traj, settings, w_e, w_du, p_max_bar, summary, valve=valve)
    constrained = constrained_update(model, fb, traj, settings, p_max_bar, valve=valve)
    if constrained is not None:
        summary["constrained"] = constrained_certificate(model, fb, traj, settings, w_e, w_du)
    return ILCProblem(axes, certs, summary, constrained)


# --- constrained learning (issue #16) -----------------------------------------------------------
def loop_model(model: LPVModelLike, fb: FeedbackConfig, axis: str) -> LoopModel:
    r"""Nominal closed loop of ``axis`` with both outputs: angle and controller output Δp.

    The realised loop of :func:`nominal_systems` (p̄ mid-range, m = 0, its delay) has state
    :math:`z = (x_p, c)` and controller output :math:`\Delta p = C_c c + D_c (r - C_p x_p)`, so
    :math:`C_u = [-D_c C_p,\ C_c]`, :math:`D_u = D_c` [bar/rad] (same A, B as the angle map).
    """
    p, d = nominal_pbar_bar(model), loop_delay_samples(model, fb)
    cl = realised_closed_loop(model, fb, axis, p, 0.0, d)  # type: ignore[arg-type]
    gains = scheduled_gains(model, fb, axis, p, 0.0)  # type: ignore[arg-type]
    _, _, Ck, Dk = controller_matrices(gains, fb)
    n_plant = cl.A.shape[0] - Ck.shape[1]
    C_u = np.hstack([-Dk[0, 0] * cl.C[:, :n_plant], Ck])
    return LoopModel(to_siso(cl, f"{axis} nominal"), C_u, float(Dk[0, 0]))


def actuation_limits(
    traj: tr.Trajectory,
    fb: FeedbackConfig,
    settings: Learning,
    p_max_bar: float,
    valve: ValveRates | None = None,
) -> ActuationLimits:
    """Limits of the constrained update along ``traj`` (``learning.constraint_*`` settings).

    ``valve``: the identified rate limits per bellows and level (:mod:`softarm.model.valve_rates`,
    measured by :mod:`softarm.pipeline.valves`); without it the stated constants
    ``learning.valve_rate_bar_s`` / ``valve_fill_rate_bar_s`` are the limits. With
    ``control.trial_gain_max_rel`` the rows' actuation is the controller's output
    (:class:`TrackingTrial`), and with ``learning.constraint_gain_rel`` the limits hold for the
    normalised command of every factor up to it
    (:class:`~softarm.ilc.constrained_rows.GainScaling`).
    """
    rate = settings.valve_rate_bar_s if settings.valve_rate_bar_s > 0 else None
    r = min(settings.constraint_gain_rel, fb.trial_gain_max_rel)
    window = gain_window(traj) if r > 0 else None
    scaling = None if window is None else GainScaling(window[1], r)
    return ActuationLimits(
        np.asarray(traj.pbar_bar, dtype=float),
        p_max_bar,
        fb.dp_limit_bar,
        rate,
        settings.constraint_margin_bar,
        traj.dt_s,
        settings.valve_fill_rate_bar_s if rate is not None else None,
        valve,
        scaling,
    )


def constrained_update(
    model: LPVModelLike,
    fb: FeedbackConfig,
    traj: tr.Trajectory,
    settings: Learning,
    p_max_bar: float | None,
    *,
    valve: ValveRates | None = None,
) -> ConstrainedNormOptimalILC | None:
    """The constrained update of ``traj`` when ``learning.constraints`` is on (else None)."""
    if not settings.constraints or p_max_bar is None:
        return None
    loops: dict[str, LoopModel] = {a: loop_model(model, fb, a) for a in AXES}
    return ConstrainedNormOptimalILC(
        loops,
        actuation_limits(traj, fb, settings, p_max_bar, valve),
        settings.qp_solver,
        relinearise=settings.constraint_relinearise,
    )


def constrained_certificate(
    model: LPVModelLike,
    fb: FeedbackConfig,
    traj: tr.Trajectory,
    settings: Learning,
    w_e: Array | float | None = None,
    w_du: Array | float | None = None,
) -> dict[str, Any]:
    """:func:`~softarm.ilc.constrained.projected_certificate` per axis over the plant set."""
    n = traj.n_samples
    nominal = nominal_systems(model, fb)
    out: dict[str, Any] = {}
    for a in AXES:
        w = make_weights(n, fb.dt_s, settings, w_e=w_e, w_du=w_du)
        dense = NormOptimalILC.from_system(nominal[a], w)
        Q, L = dense.learning_matrices()
        P = dense.P
        M = P.T @ (w.w_e.matrix() @ P) + w.w_du.matrix() + w.derivative_penalty()
        plants = {"nominal": nominal[a], **certificate_plants(model, fb, a, settings)}
        lifted = {k: lifted_matrix(s, n) for k, s in plants.items()}
        cert = projected_certificate(Q, L, M, lifted)
        out[a] = {k: v for k, v in cert.items() if k != "sigma_M"}
    out["monotone"] = all(out[a]["monotone"] for a in AXES)
    return out


def robust_problem(
    model: LPVModelLike,
    fb: FeedbackConfig,
    traj: tr.Trajectory,
    settings: Learning,
    w_e: Array | float | None,
    w_du: Array | float | None,
    p_max_bar: float | None,
    first: dict[str, Any],
    *,
    valve: ValveRates | None = None,
) -> ILCProblem:
    r"""The problem with :math:`W_{\Delta u}` raised by 2, 4, … up to
    ``learning.robust_du_max_factor`` until the certificate is monotone (σ_max < 1 on every
    plant: a smaller, more averaging step).

    Called for a law that converges (ρ < 1) but is not monotone: the certificate's verdict then
    changes the update instead of only being reported. If no factor makes it monotone, the
    original weights are kept: a larger :math:`W_{\Delta u}` that buys no guarantee only slows
    the learning (on the default cycle, σ_max 1.002 → 1.039 at ×64, and the worst ejection
    error over 50 trials rose from 0.84° to 0.98° in α); ``summary["robust_weights"]`` records
    what was tried.
    """
    base = settings.w_du if w_du is None else w_du
    f, last = 2.0, None
    while f <= settings.robust_du_max_factor:
        p = ilc_problem(
            model, fb, traj, settings, w_e, np.asarray(base) * f, p_max_bar, False, valve=valve
        )
        last = (f, p)
        if p.summary["monotone"]:
            break
        f *= 2.0
    assert last is not None
    f, p = last
    use = bool(p.summary["monotone"])
    if not use:
        p = ilc_problem(model, fb, traj, settings, w_e, w_du, p_max_bar, False, valve=valve)
    p.summary["robust_weights"] = {
        "w_du_factor": f if use else 1.0,
        "monotone": p.summary["monotone"],
        "sigma_max_before": first["sigma_max"],
        "sigma_max_after": p.summary["sigma_max"],
        "rule": "W_du doubled until sigma_max < 1 on every certified plant",
    }
    return p
