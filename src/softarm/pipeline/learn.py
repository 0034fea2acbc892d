"""Step: serial norm-optimal ILC of one task (paper Sec. V-B, VI-A, Figs. 8–9).

One trial is a reset of the cell's backend (trial index j, slow state kept) and the closed-loop
tracking policy with the current correction. Before learning, the certificate (ρ, σ_max of
Q − L·P over the LPV grid and the identified model's uncertainty) must pass, unless
``override_certificate``. After learning the best correction (the driver's judgement, see
:mod:`softarm.ilc.driver`) is repeated ``learning.repeats`` times to measure the non-repetitive
floor; it is the step's value. With ``learning.constraints`` the update respects the bellows
pressure, Δp and valve-rate limits (:mod:`softarm.ilc.constrained`).

Files in ``workdir``: ``certificate.json``, ``learning/`` (the driver's durable state, so a
killed run resumes), ``trials/iter_NNNNN.json`` (one per iteration) and, with
``control.trial_gain_max_rel`` > 0, ``gain_reference.json`` (the trials' gain reference after the
last completed trial, continued on resume).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from softarm.control.trial_gain import GAIN_REFERENCE
from softarm.model.params import AXES
from softarm.pipeline.cell import Cell, StepResult
from softarm.pipeline.cell_state import CellState
from softarm.pipeline.errors import RunFailedError, UserError

Progress = Callable[[int, int], None]
FLOOR_INDEX = 100_000  # trial indices of the floor repeats (distinct from every iteration)


def learn_phase(
    cfg: Any,
    cell: Cell,
    model: Any,
    task: str,
    workdir: Path,
    iterations: int | None = None,
    resume: bool = False,
    override_certificate: bool = False,
    progress: Progress | None = None,
    valve_rates: Any = None,
) -> StepResult:
    """Learn ``task`` (``carry``, ``return`` or ``pick``) for ``iterations`` updates.

    ``valve_rates`` (:class:`softarm.model.valve_rates.ValveRates`, measured by
    :mod:`softarm.pipeline.valves`) are the rate limits of the constrained update; without them
    it uses the stated ``learning.valve_rate_bar_s`` / ``valve_fill_rate_bar_s``.

    Returns the learning metrics (error per iteration, floor, certificate) with the figures
    ``iterations`` and ``convergence``; ``value`` is the final correction [rad per axis].

    Raises
    ------
    UserError
        Unknown task, or the certificate fails without ``override_certificate``.
    RunFailedError
        The learning aborted (divergence guard, protective stop).
    """
    from softarm.control.trajectories import TrajectoryError
    from softarm.control.trial_gain import resume_note, save_reference
    from softarm.ilc import DriverConfig, LearningAborted, LearningDriver
    from softarm.tasks import learning as lt
    from softarm.tasks import track_experiment as te
    from softarm.tasks.lifted_model import lifted_model_update

    if task not in lt.TASKS:
        raise UserError(f"--task: {task!r} is not one of {', '.join(lt.TASKS)}")
    ls = cfg.learning
    n_iter = ls.iterations if iterations is None else iterations
    fb = te.feedback_config(cfg, model)
    try:
        traj, load = lt.task_trajectory(task, model, cfg)
    except TrajectoryError as exc:  # e.g. a stiffness path or an approach outside the range
        raise UserError(f"--task {task}: {exc}") from None
    problem = certified_problem(
        model, fb, traj, ls, workdir, override_certificate, cfg.safety.max_pressure_bar,
        valve=valve_rates,
    )  # fmt: skip
    cert = problem.summary
    try:
        lifted = lifted_model_update(model, fb, traj.n_samples, ls)
    except ValueError as exc:  # e.g. broyden with a QP solver that cannot take it
        raise UserError(f"--set: {exc}") from None
    backend, trial = _tracking_trial(cfg, cell, model, fb, traj, load, workdir, resume)
    dcfg = DriverConfig(
        n_trials=n_iter + 1,
        correction_bound=math.radians(ls.correction_bound_deg),
        max_masked_fraction=min(0.95, lt.preroll_samples(traj) / traj.n_samples + 0.2),
        step_decay_start=ls.step_decay_start,
        step_decay_trials=ls.step_decay_trials,
    )
    try:
        driver = LearningDriver(
            problem.axes,
            trial,
            workdir / "learning",
            dcfg,
            problem.certificates,
            override_certificate=override_certificate,
            resume=resume,
            force=not resume,
            constrained=problem.constrained,
            kick_model=lt.kick_model(model, fb, traj.n_samples),
            lifted_model=lifted,
        )
    except FileExistsError as exc:
        raise UserError(f"--out: {exc}") from None
    arm = CellState(cell, backend, workdir / "learning" / "cell_state.json")
    arm.restore(driver.state.trial)
    if resume and trial.gain_reference is not None:
        if note := resume_note(workdir / GAIN_REFERENCE, driver.state.trial):
            warnings.warn(note, stacklevel=1)
    while driver.state.trial < dcfg.n_trials:
        try:
            driver.step()
        except LearningAborted as exc:
            raise RunFailedError(f"learning aborted: {exc}") from None
        arm.save(driver.state.trial)
        if trial.gain_reference is not None:  # with the arm's snapshot: exact on resume
            save_reference(workdir / GAIN_REFERENCE, trial.gain_reference, driver.state.trial)
        if progress is not None:
            progress(driver.state.trial, dcfg.n_trials)
    trial.on_trial = None
    best = driver.best_correction  # the best-judged correction, not merely the last
    floor = lt.repeat_floor(trial, best, ls.repeats, FLOOR_INDEX)
    backend.close()
    metrics = learning_metrics(driver.state.history, floor, cert, task, model, traj)
    res = StepResult(f"learn_{task}", metrics, value=best)
    res.figures.update(_figures(workdir, task, traj, metrics))
    return res


def _tracking_trial(
    cfg: Any, cell: Cell, model: Any, fb: Any, traj: Any, load: float, workdir: Path,
    resume: bool,
) -> tuple[Any, Any]:  # fmt: skip
    """A backend of ``cell`` with ``load`` [kg] mounted and the tracking trial on it, which
    stores each iteration in ``workdir/trials/iter_NNNNN.json``; with
    ``control.trial_gain_max_rel`` > 0 its gain reference is continued from
    ``workdir/gain_reference.json`` on ``resume``."""
    from softarm.control.trial_gain import kept_reference
    from softarm.results import write_json
    from softarm.tasks import learning as lt

    try:
        ref = kept_reference(workdir / GAIN_REFERENCE, fb.trial_gain_max_rel, resume=resume)
    except ValueError as exc:  # a damaged file of the interrupted run
        raise UserError(f"--resume: {exc}") from None
    ls = cfg.learning
    backend = cell.backend(load_kg=load)
    trial = lt.TrackingTrial(
        backend,
        model,
        fb,
        traj,
        settle_s=ls.settle_s,
        p_max_bar=cfg.safety.max_pressure_bar,
        reset=lambda sp, settle, index: cell.reset(backend, sp, settle, index),
        observer=cell.observer(backend),
        on_trial=lambda rec: write_json(
            workdir / "trials" / f"iter_{rec.index:05d}.json",
            {**rec.__dict__, "iteration": rec.index},
        ),
        gain_reference=ref,
    )
    return backend, trial


def certified_problem(
    model: Any,
    fb: Any,
    traj: Any,
    settings: Any,
    workdir: Path,
    override: bool,
    p_max_bar: float | None = None,
    *,
    valve: Any = None,
) -> Any:
    """The learning problem of ``traj`` with its certificate saved in
    ``workdir/certificate.json``; a failed certificate refuses learning unless ``override``.
    ``p_max_bar`` [bar] is the bellows limit and ``valve`` the rate limits of the constrained
    update (``learning.constraints``).
    """
    from softarm.results import write_json
    from softarm.tasks import learning as lt

    try:
        problem = lt.ilc_problem(model, fb, traj, settings, p_max_bar=p_max_bar, valve=valve)
    except ValueError as exc:  # the actuation limits refuse the trajectory (e.g. p̄'s own rate)
        raise UserError(f"learning.constraints: {exc}") from None
    if problem.constrained is not None:
        lim = problem.constrained.limits
        problem.summary["valve_rates"] = (
            lim.valve.record() if lim.valve is not None else {"source": "stated"}
        )
    cert = problem.summary
    plants = {a: c.summary() for a, c in problem.certificates.items()}
    write_json(workdir / "certificate.json", {**cert, "plants": plants})
    if not (cert["converges"] and cert.get("within_correction_bound", True)) and not override:
        raise UserError(_refusal(cert, workdir))
    return problem


def _refusal(cert: dict[str, Any], workdir: Path) -> str:
    if cert["converges"]:  # converges, but to a correction beyond the clamp
        u = cert["predicted_max_correction_deg"]
        desc = ", ".join(f"{a}: {v:.0f}°" for a, v in u.items())
        return (
            f"certificate failed, learning refused: the converged correction needs |δr| up to "
            f"{desc}, beyond learning.correction_bound_deg = {cert['correction_bound_deg']:g}°; "
            f"the loop is too slow for this task (transport delay, crossover): slow the task "
            f"(pick_and_place.time_scale) or pass --override-certificate "
            f"(see {workdir / 'certificate.json'})"
        )
    bad = {a: (cert["spectral_radius"][a], cert["worst_plant"][a]) for a in AXES}
    desc = "; ".join(f"{a}: rho={r:.3f} at {p}" for a, (r, p) in bad.items() if r >= 1)
    return (
        f"certificate failed, learning refused: the iteration cannot converge on every "
        f"certified plant ({desc}); change the learning weights or pass "
        f"--override-certificate (see {workdir / 'certificate.json'})"
    )


def learning_metrics(
    history: list[dict[str, Any]],
    floor: dict[str, Any],
    cert: dict[str, Any],
    task: str,
    model: Any,
    traj: Any,
) -> dict[str, Any]:
    """Error per iteration [deg] (None for a skipped trial), the floor and the certificate."""
    from softarm.tasks import learning as lt
    from softarm.tasks.tracking import PRESSURE_KEYS

    rms = {a: [h["axes"][a]["rms_deg"] if h["valid"] else None for h in history] for a in AXES}
    mx = {a: [h["axes"][a]["max_deg"] if h["valid"] else None for h in history] for a in AXES}
    conv = {k: {a: sum(v[a]) / len(v[a]) for a in AXES} for k, v in floor["repeats"].items()}
    return {
        "task": task,
        "iterations": len(history) - 1,
        "horizon_samples": traj.n_samples,
        "preroll_samples": lt.preroll_samples(traj),
        "rms_error_deg": rms,
        "max_error_deg": mx,
        "valid": [bool(h["valid"]) for h in history],
        "actions": [h.get("action") for h in history],
        # the commanded pressures per iteration and repeat: highest setpoint [bar], the samples
        # the clip to safety.max_pressure_bar cut (a command within the limits: 0), and the
        # highest measured bellows pressure [bar] at the outer rate
        **{k: [h.get("info", {}).get(k) for h in history] for k in PRESSURE_KEYS},
        "repeat_pressure": floor.get("repeat_pressure"),
        "non_repetitive_floor_deg": floor["floor_deg"],
        "non_repetitive_floor_definition": (
            "final correction repeated K times (own disturbances each); per sample the std "
            "(ddof=1) of the measured angle across the K trials; RMS over the task samples"
        ),
        "floor_repeats": floor["repeats"],
        "converged_mean_over_repeats_deg": conv,
        # undefined (None) on an arm without trial-to-trial variation (floor 0)
        "converged_over_floor": {
            a: conv["rms_error_deg"][a] / f if (f := floor["floor_deg"][a]) > 0 else None
            for a in AXES
        },
        "certificate": cert,
        "paper": lt.PAPER[task],
        "model_source": model.metadata.get("source", "identified") if model.metadata else None,
    }


def _figures(workdir: Path, task: str, traj: Any, metrics: dict[str, Any]) -> dict[str, Any]:
    import numpy as np

    from softarm.ilc.storage import read_json
    from softarm.tasks import learn_plots as lp
    from softarm.tasks import learning as lt

    valid = [i for i, v in enumerate(metrics["valid"]) if v]
    if not valid:
        return {}
    first = read_json(workdir / "trials" / f"iter_{valid[0]:05d}.json")
    last = read_json(workdir / "trials" / f"iter_{valid[-1]:05d}.json")
    t0 = max(lt.preroll_samples(traj) - 1, 0) * traj.dt_s
    title = f"softarm learn --task {task}: iteration {first['iteration']} vs {last['iteration']}"
    return {
        "iterations": lp.iterations_figure(
            first,
            last,
            t0,
            title,
            with_radius=task == "pick",
            with_pbar=bool(np.ptp(np.asarray(traj.pbar_bar, dtype=float)) > 0.0),
        ),
        "convergence": lp.convergence_figure(
            metrics["rms_error_deg"],
            metrics["max_error_deg"],
            metrics["non_repetitive_floor_deg"],
            metrics["paper"],
            f"softarm learn --task {task}: error per iteration (log scale)",
        ),
    }
