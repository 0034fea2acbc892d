"""Step: closed-loop tracking with the gain-scheduled controller (paper Sec. V-A, Fig. 7)."""

from __future__ import annotations

from typing import Any

from softarm.pipeline.cell import Cell, StepResult
from softarm.pipeline.errors import UserError


def track(
    cfg: Any,
    cell: Cell,
    model: Any,
    trajectory: str = "carry",
    mass_kg: float | None = None,
    both: bool = True,
    closed_loop_sine: bool = True,
    seed: int = 0,
) -> StepResult:
    """Track ``trajectory`` (``carry``, ``return`` or a waypoint file) with feedback only.

    Runs with the load ``mass_kg`` (default ``arm.load_mass_kg``) mounted and scheduled and,
    with ``both``, without load; checks stability over the (p̄, m) grid of the identified
    ``model`` with and without the measurement delay; with ``closed_loop_sine`` compares the
    nominal closed-loop model (the one the learning uses) with a closed-loop stepped sine.
    """
    from softarm.control.margins import mass_tolerance_table
    from softarm.control.trajectories import TrajectoryError
    from softarm.tasks import track_experiment as te
    from softarm.tasks import track_plots as tp

    m = cfg.arm.load_mass_kg if mass_kg is None else mass_kg
    try:
        traj = te.build_trajectory(trajectory, m, model, cfg)
    except TrajectoryError as exc:
        raise UserError(f"--trajectory: {exc}") from None
    fb = te.feedback_config(cfg, model)

    def make_backend(load_kg: float) -> Any:
        return cell.backend(load_kg=load_kg)

    results = te.run_cases(make_backend, model, fb, traj, m, cfg, cell.observer, both)
    metrics: dict[str, Any] = {
        "trajectory": trajectory,
        "mass_kg": m,
        "kappa": {"alpha": fb.kappa_alpha, "beta": fb.kappa_beta},
        "crossover_rad_s": te.crossover_rad_s(cfg, model),
        "phase_margin_target_deg": cfg.control.phase_margin_deg,
        "crossover_rule": cfg.control.crossover_rule,
        "reference_prefilter": fb.prefilter,
        "transport_delay_s": float(getattr(model, "transport_delay_s", 0.0)),
    }
    res = StepResult("track", metrics, value=fb)
    for case, r in results.items():
        suffix = "_no_load" if case == "no load" else "_with_load"
        cm = r.metrics()
        for key in ("rms_error_deg", "max_error_deg", "invalid_frames", "nonfinite_commands"):
            metrics[key + suffix] = cm[key]
        metrics["rms_error_deg"], metrics["max_error_deg"] = (
            cm["rms_error_deg"],
            cm["max_error_deg"],
        )
        res.signals[f"signals{suffix}"] = (r.log, {"case": case, "seed": seed})
    metrics["paper_iteration0_with_load"] = te.PAPER_ITERATION0_WITH_LOAD
    report = getattr(cell, "realtime_report", None)  # a cell on a real-time link
    if report is not None:
        metrics["realtime"] = report()
    what = "feedback + reference prefilter" if fb.prefilter != "none" else "feedback only"
    title = f"Tracking, trajectory {trajectory}, {what} (ILC iteration 0)"
    res.figures["tracking"] = tp.tracking_figure(results, title)
    delay, masses = te.delay_samples(cfg, model), te.mass_grid_kg(cfg)
    stab = te.stability_summary(model, fb, delay, masses)
    metrics["stability"] = {
        **stab["summary"],
        "without_delay": te.stability_summary(model, fb, 0, masses)["summary"],
        "mass_schedule_tolerance": mass_tolerance_table(model, fb, masses, delay),
    }
    res.figures["stability"] = tp.stability_figure(stab["rows"], delay)
    if closed_loop_sine:
        cmp = te.compare_closed_loop(make_backend, model, fb, cfg)
        metrics.update(te.closed_loop_metrics(cmp))
        res.figures["closed_loop_model"] = tp.closed_loop_figure(
            {a: f.freq_hz for a, f in cmp.measured.items()},
            {a: f.T for a, f in cmp.measured.items()},
            cmp.models,
            pbar_bar=0.5 * sum(model.pbar_range_bar),
        )
    return res
