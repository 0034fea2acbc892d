"""The ``softarm track`` experiment: tracking with and without load, stability, nominal model.

Backends are made by a caller-supplied factory ``make_backend(mounted_load_kg)`` (the CLI builds
the twin), so this module never sees the twin.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from softarm.allocation import BellowsGeometry
from softarm.arm_spec import gravity_direction
from softarm.backends.base import Backend
from softarm.config import StackConfig
from softarm.control import trajectories as tr
from softarm.control.closed_loop import (
    nominal_pbar_bar,
    pbar_grid_bar,
    realised_closed_loop,
    stability_grid,
    stability_table,
)
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.control.tuning import crossover_for_phase_margin, transport_delay_s, tuned_config
from softarm.model.params import AXES
from softarm.tasks.closed_loop_sine import ClosedLoopFRF, measure_closed_loop, model_response
from softarm.tasks.tracking import TrackingResult, run_tracking

BackendFactory = Callable[[float], Backend]
# Paper Sec. VI (ILC iteration 0 = feedback only), aggressive trajectory with the load, α.
PAPER_ITERATION0_WITH_LOAD = {"alpha": {"rms_error_deg": 3.3, "max_error_deg": 18.9}}
# ω_c of the grid-margin rule for the last (model, control settings): the bisection takes ≈ 2 s
# and the pipeline builds the controller configuration once per step.
_GRID_CROSSOVER: dict[tuple[Any, ...], tuple[object, float]] = {}


def crossover_rad_s(cfg: StackConfig, model: LPVModelLike) -> float:
    """``control.crossover_rad_s`` if set; else, by ``control.crossover_rule``:

    * ``phase_margin``: the crossover of ``control.phase_margin_deg`` on the ideal loop
      (:func:`softarm.control.tuning.crossover_for_phase_margin`, with the model's τ), at most
      ``control.crossover_max_rad_s``;
    * ``grid_margins``: the largest ω_c whose realised sampled loop keeps
      ``control.grid_phase_margin_deg`` and ``control.grid_gain_margin_db`` on both axes over the
      (p̄, m) grid of the stability table (:func:`mass_grid_kg`, :func:`delay_samples`;
      :func:`softarm.control.margins.crossover_for_grid_margins`).
    """
    c = cfg.control
    if c.crossover_rad_s is not None:
        return c.crossover_rad_s
    dt = 1.0 / cfg.timing.outer_rate_hz
    if c.crossover_rule == "grid_margins":
        key = (id(model), c.model_dump_json(), dt, cfg.learning.mass_max_kg, cfg.arm.load_mass_kg)
        hit = _GRID_CROSSOVER.get(key)
        if hit is not None and hit[0] is model:  # the same model object (ids are reused)
            return hit[1]
        from softarm.control.margins import crossover_for_grid_margins

        w = crossover_for_grid_margins(
            model,
            margin_base_config(cfg),
            phase_margin_deg=c.grid_phase_margin_deg,
            gain_margin_db=c.grid_gain_margin_db,
            masses_kg=mass_grid_kg(cfg),
            delay_samples=delay_samples(cfg, model),
            crossover_max_rad_s=c.grid_crossover_max_rad_s,
            pbar_nominal_bar=nominal_pbar_bar(model),
        )
        _GRID_CROSSOVER.clear()  # one model at a time
        _GRID_CROSSOVER[key] = (model, w)
        return w
    w = crossover_for_phase_margin(
        model,
        c.phase_margin_deg,
        tau_f_s=c.tau_f_s,
        dt_s=dt,
        measurement_delay_s=c.measurement_delay_s,
    )
    return min(w, c.crossover_max_rad_s)


def margin_base_config(cfg: StackConfig) -> FeedbackConfig:
    """The controller settings a crossover rule searches over (its κ are replaced): roll-off,
    output limit and period from ``cfg``."""
    c = cfg.control
    return FeedbackConfig(
        tau_f_s=c.tau_f_s,
        dp_limit_bar=c.dp_limit_bar,
        dt_s=1.0 / cfg.timing.outer_rate_hz,
        p_max_bar=cfg.safety.max_pressure_bar,
        pressure_margin_bar=c.pressure_margin_bar,
    )


def feedback_config(cfg: StackConfig, model: LPVModelLike) -> FeedbackConfig:
    """Controller configuration from ``cfg.control`` with κ_i = ω_c / η_i(p̄_nom), p̄_nom the
    middle of the model's range and ω_c from :func:`crossover_rad_s`.

    The gravity direction of the feedforward and the bellows placement of ξ come from the arm
    description (``arm.orientation``, ``arm.bellows_angles_deg``). The output limit is the
    bellows limit through that ξ: every setpoint ≤ ``safety.max_pressure_bar`` −
    ``control.pressure_margin_bar`` at the command's p̄ (the exact hexagon for the paper's
    placement), capped per axis by ``control.dp_limit_bar`` when it is set.
    """
    c = cfg.control
    fb = tuned_config(
        model,
        crossover_rad_s=crossover_rad_s(cfg, model),
        tau_f_s=c.tau_f_s,
        dp_limit_bar=c.dp_limit_bar,
        dt_s=1.0 / cfg.timing.outer_rate_hz,
        kappa=(c.kappa_alpha, c.kappa_beta),
        pbar_nominal_bar=nominal_pbar_bar(model),
        p_max_bar=cfg.safety.max_pressure_bar,
        pressure_margin_bar=c.pressure_margin_bar,
    )
    return replace(
        fb,
        gravity_dir=gravity_direction(cfg.arm.orientation),
        bellows=BellowsGeometry(cfg.arm.bellows_angles_deg),
        prefilter=c.reference_prefilter,
        measurement_delay_s=c.measurement_delay_s,
        trial_gain_max_rel=c.trial_gain_max_rel,
    )


def delay_samples(cfg: StackConfig, model: LPVModelLike | None = None) -> int:
    """Loop delay in whole outer samples: the measurement delay rounded *up* (conservative for
    the margins) plus the model's transport delay τ rounded, ``round(τ f_outer)``."""
    f = cfg.timing.outer_rate_hz
    tau = 0.0 if model is None else transport_delay_s(model)
    return math.ceil(cfg.control.measurement_delay_s * f - 1e-9) + round(tau * f)


def limits(cfg: StackConfig) -> tr.TrajectoryLimits:
    """Trajectory limits from the safety section, with the arm's bellows placement and gravity
    direction (``arm.bellows_angles_deg``, ``arm.orientation``) for the pressure check."""
    return tr.TrajectoryLimits(
        angle_limit_deg=cfg.safety.angle_limit_deg,
        angle_margin_deg=cfg.safety.angle_margin_deg,
        p_max_bar=cfg.safety.max_pressure_bar,
        bellows=BellowsGeometry(cfg.arm.bellows_angles_deg),
        gravity_dir=gravity_direction(cfg.arm.orientation),
    )


def build_trajectory(
    spec: str, mass_kg: float, model: LPVModelLike, cfg: StackConfig
) -> tr.Trajectory:
    """``carry``, ``return`` (at the lowest p̄ of the model's range) or a waypoint file, checked
    against the limits with the model (a move outside them is refused naming the limit).

    Raises
    ------
    TrajectoryError
        Naming the waypoint/sample and field.
    """
    hold_after, dt = cfg.experiments.tracking.hold_after_s, cfg.timing.outer_dt_s
    lo = model.pbar_range_bar[0]  # the built-in moves run at the softest identified p̄
    if spec == "carry":
        traj = tr.carry(load_kg=mass_kg, hold_after_s=hold_after, dt_s=dt, pbar_bar=lo)
    elif spec == "return":
        traj = tr.return_move(hold_after_s=hold_after, dt_s=dt, pbar_bar=lo)
    else:
        path = Path(spec)
        if not path.is_file():
            raise tr.TrajectoryError(f"--trajectory: {spec!r} is neither carry, return nor a file")
        from softarm.control.waypoints import load_trajectory

        traj = load_trajectory(path, model=model, limits=limits(cfg), dt_s=dt)
    tr.check_trajectory(traj, model, limits(cfg))
    return traj


def with_mass(traj: tr.Trajectory, mass_kg: float) -> tr.Trajectory:
    """The same trajectory with a constant mass schedule (a mounted load does not change)."""
    m = np.full(traj.n_samples, mass_kg)
    return tr.Trajectory(traj.dt_s, traj.alpha_rad, traj.beta_rad, traj.pbar_bar, m, traj.phases)


def run_cases(
    make_backend: BackendFactory,
    model: LPVModelLike,
    fb: FeedbackConfig,
    traj: tr.Trajectory,
    mass_kg: float,
    cfg: StackConfig,
    observer_for: Callable[[Backend], Any] | None = None,
    both: bool = True,
) -> dict[str, TrackingResult]:
    """Track ``traj`` with the load ``mass_kg`` mounted and scheduled, and (``both``) without."""
    cases = {"no load": 0.0} if both or mass_kg == 0.0 else {}
    if mass_kg > 0.0:
        cases[f"with load {mass_kg:g} kg"] = mass_kg
    out = {}
    for name, m in cases.items():
        backend = make_backend(m)
        obs = observer_for(backend) if observer_for is not None else None
        out[name] = run_tracking(
            backend,
            model,
            fb,
            with_mass(traj, m),
            settle_s=cfg.experiments.tracking.settle_s,
            p_max_bar=cfg.safety.max_pressure_bar,
            observer=obs,
        )
    return out


def mass_grid_kg(cfg: StackConfig) -> list[float]:
    """Loads of the stability grid [kg]: 4 evenly over [0, m], m = the larger of
    ``learning.mass_max_kg`` and ``arm.load_mass_kg``."""
    m = max(cfg.learning.mass_max_kg, cfg.arm.load_mass_kg)
    return sorted({float(v) for v in np.linspace(0.0, m, 4)})


def stability_summary(
    model: LPVModelLike, fb: FeedbackConfig, delay: int, masses_kg: list[float] | None = None
) -> dict[str, Any]:
    """Poles and margins over the (p̄, m) grid at the given loop delay [samples]: p̄ at 5 points
    evenly over the model's range, m over ``masses_kg`` (default 0, 0.1, 0.2, 0.3 kg)."""
    masses = [0.0, 0.1, 0.2, 0.3] if masses_kg is None else masses_kg
    rows = stability_grid(model, fb, pbar_grid_bar(model), masses, delay)
    finite_gm = [r.gain_margin for r in rows if math.isfinite(r.gain_margin)]
    return {
        "rows": rows,
        "summary": {
            "delay_samples": delay,
            "all_stable": all(r.stable for r in rows),
            "max_pole_abs": max(r.max_pole_abs for r in rows),
            "min_phase_margin_deg": min(r.phase_margin_deg for r in rows),
            "min_gain_margin": min(finite_gm) if finite_gm else math.inf,
            "min_gain_margin_db": 20 * math.log10(min(finite_gm)) if finite_gm else math.inf,
            "min_stability_margin": min(r.stability_margin for r in rows),
            "min_delay_margin_s": min(r.delay_margin_s for r in rows),
            "gain_crossover_rad_s_range": [
                min(r.gain_crossover_rad_s for r in rows),
                max(r.gain_crossover_rad_s for r in rows),
            ],
            "table": stability_table(rows),
        },
    }


@dataclass(frozen=True)
class ClosedLoopComparison:
    """Measured closed-loop FRFs and the candidate nominal models' responses."""

    measured: dict[str, ClosedLoopFRF]
    models: dict[str, dict[str, np.ndarray]]
    rel_error: dict[str, dict[str, np.ndarray]]
    best: str


def compare_closed_loop(
    make_backend: BackendFactory,
    model: LPVModelLike,
    fb: FeedbackConfig,
    cfg: StackConfig,
    delays: tuple[int, ...] = (0, 1),
) -> ClosedLoopComparison:
    """Closed-loop stepped sine on each axis vs the realised closed loop at the nominal p̄ (the
    middle of the model's range), with ``delays`` + round(τ f) samples.

    The experiment validates the feedback loop's model, so the reference prefilter (outside the
    loop, ``FeedbackConfig.prefilter``) is not applied: with it the measured response would be
    the prefilter's inverse times the loop, ≈ 1, not the loop the model predicts."""
    tcfg = cfg.experiments.tracking
    loop = replace(fb, prefilter="none")
    measured: dict[str, ClosedLoopFRF] = {
        axis: measure_closed_loop(
            make_backend(0.0),
            model,
            loop,
            axis,
            amplitude_rad=math.radians(tcfg.sine_amplitude_deg),
            n_periods=tcfg.sine_periods,
            n_discard=tcfg.sine_discard_periods,
            settle_s=tcfg.settle_s,
            p_max_bar=cfg.safety.max_pressure_bar,
        )
        for axis in AXES
    }
    models: dict[str, dict[str, np.ndarray]] = {}
    errs: dict[str, dict[str, np.ndarray]] = {}
    n_tau = round(transport_delay_s(model) / fb.dt_s)
    for d in (n_tau + d0 for d0 in delays):
        name = f"realised, delay {d} sample(s)"
        models[name], errs[name] = {}, {}
        for axis in AXES:
            cl = realised_closed_loop(model, fb, axis, nominal_pbar_bar(model), 0.0, d)
            g = model_response(cl, measured[axis].freq_hz)
            models[name][axis] = g
            errs[name][axis] = np.abs(g - measured[axis].T) / np.abs(measured[axis].T)
    best = min(errs, key=lambda n: max(float(np.max(e)) for e in errs[n].values()))
    return ClosedLoopComparison(measured, models, errs, best)


def closed_loop_metrics(cmp: ClosedLoopComparison, band_hz: float = 5.0) -> dict[str, Any]:
    """``closed_loop_model_max_rel_error`` of the best model plus per-frequency arrays."""
    best = cmp.rel_error[cmp.best]
    per_model = {}
    for name, e in cmp.rel_error.items():
        per_model[name] = {
            "max_rel_error": max(float(np.max(v)) for v in e.values()),
            f"max_rel_error_below_{band_hz:g}_hz": max(
                float(np.max(v[cmp.measured[a].freq_hz <= band_hz])) for a, v in e.items()
            ),
        }
    return {
        "closed_loop_model_max_rel_error": per_model[cmp.best]["max_rel_error"],
        "closed_loop_model": {
            "chosen": cmp.best,
            "per_model": per_model,
            "freq_hz": {a: cmp.measured[a].freq_hz for a in AXES},
            "measured_gain": {a: np.abs(cmp.measured[a].T) for a in AXES},
            "measured_phase_deg": {a: np.degrees(np.angle(cmp.measured[a].T)) for a in AXES},
            "rel_error": {a: best[a] for a in AXES},
        },
    }
