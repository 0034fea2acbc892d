"""The pick-and-place application end to end (paper Sec. VI-B), on any cell.

Stages, each in its own sub-directory of the run and recorded in ``RUN/manifest.jsonl``:
``lissajous``, ``identify`` (skipped when a model is given), ``track``, ``learn_pick``,
``learn_carry``, ``learn_return``, ``joint`` (warm start from the phases — or from a given
correction — then joint learning over the cycle with the object; each iteration a real trial),
``iteration0`` (trials without learning), ``trials`` (N consecutive cycles with the learnt
correction, one line each in ``RUN/trials/manifest.jsonl``), then ``RUN/metrics.json``.

Resume skips what the run already holds: a finished stage is not run again; the trial stages
run only the trials not yet in their manifests, so a larger ``trials`` extends a finished run.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from softarm.control.trial_gain import GAIN_REFERENCE
from softarm.model.params import AXES
from softarm.pipeline.cell import Cell, save_result
from softarm.pipeline.cell_state import CellState
from softarm.pipeline.errors import RunFailedError, UserError
from softarm.pipeline.stages import ProgressFactory, Stages, no_progress

TASKS = ("pick", "carry", "return")


def build_cycle(cfg: Any, model: Any) -> Any:
    """The pre-rolled cycle of ``pick_and_place``, checked against the model and the limits."""
    from softarm.control.trajectories import TrajectoryError
    from softarm.tasks import cycle as cy
    from softarm.tasks import track_experiment as te

    try:
        cycle = cy.build_cycle(
            cfg.pick_and_place,
            cy.object_mass_kg(cfg),
            cfg.arm.pbar_range_bar,
            dt_s=cfg.timing.outer_dt_s,
        )
        cycle = _with_stiffness_path(cycle, cfg, model)
        cy.check_cycle(cycle, model, te.limits(cfg))
    except TrajectoryError as exc:
        raise UserError(f"pick_and_place: the cycle fails the trajectory checks: {exc}") from None
    return cycle.with_preroll(cfg.pick_and_place.preroll_s)


def _with_stiffness_path(cycle: Any, cfg: Any, model: Any) -> Any:
    """The cycle with ``pick_and_place.stiffness_path_bar`` added to its planned p̄, bounded by
    the identified model's p̄ range (the arm's when no model is given yet)."""
    import dataclasses

    from softarm.control import stiffness_path as sp

    path = sp.StiffnessPath.from_vector(cfg.pick_and_place.stiffness_path_bar)
    if path.is_zero:
        return cycle
    rng = cfg.arm.pbar_range_bar if model is None else model.pbar_range_bar
    shape = cfg.pick_and_place.return_stiffness_shape
    traj = sp.apply_path(cycle.trajectory, path, rng, shape)
    return dataclasses.replace(cycle, trajectory=traj)


def pick_and_place(
    cfg: Any,
    cell: Cell,
    run_dir: Path,
    *,
    trials: int | None = None,
    iterations: int | None = None,
    model: Any = None,
    initial: dict[str, Any] | None = None,
    override_certificate: bool = False,
    seed: int = 0,
    progress: ProgressFactory = no_progress,
    echo: Any = print,
) -> dict[str, Any]:
    """Run (or resume) the whole application into ``run_dir``; returns ``RUN/metrics.json``.

    ``model`` skips identification; ``initial`` (a correction on this cycle, e.g.
    :func:`resampled_correction` of another run) starts the joint learning there instead of the
    warm start from the phases, and ``track``/``learn_*`` are skipped.
    """
    from softarm.pipeline.decouple import decouple
    from softarm.pipeline.identify import identify, load_model
    from softarm.results import write_json

    t_session = time.perf_counter()
    pp_cfg = cfg.pick_and_place
    n_trials = pp_cfg.trials if trials is None else trials
    n_iter = pp_cfg.joint_iterations if iterations is None else iterations
    build_cycle(cfg, model)  # refuse a bad cycle before any experiment runs
    check_task = getattr(cell, "check_task", None)
    if check_task is not None:  # a cell that cannot stage the task (e.g. a hanging twin)
        check_task("pick_and_place")
    st = Stages(run_dir, lambda msg: echo(f"pick-and-place: {msg}"))
    st.run("lissajous", lambda: save_result(decouple(cfg, cell, seed), run_dir / "lissajous"))
    if model is None:
        st.run("identify", lambda: save_result(identify(cfg, cell, seed), run_dir / "identify"))
        model = load_model(run_dir / "identify" / "model.json")
    from softarm.pipeline import return_path as rp
    from softarm.pipeline.valves import rates_for

    if cfg.learning.constraints:  # the only user of the valves' measured rate limits
        st.run("valves", lambda: rates_for(cfg, cell, model, run_dir))
    valves = rates_for(cfg, cell, model, run_dir)  # measured just now or before; None if unused
    if cfg.pick_and_place.return_bar_candidates is not None and initial is None:
        st.run("return_path", lambda: rp.choose(cfg, cell, model, run_dir, override_certificate,
                                                valves))  # fmt: skip
        cfg = rp.chosen(cfg, run_dir)  # the chosen return coefficient from here on
    cycle = build_cycle(cfg, model)
    from softarm.pipeline import mass_calibration as mc
    from softarm.tasks.cycle import mass_unknown

    if mass_unknown(cfg):  # a known object needs no estimate (it is only logged)
        st.run(
            "mass_calibration",
            lambda: mc.calibrate(cfg, cell, model, run_dir / "mass_calibration", cycle),
        )
    sources = None
    if initial is None:
        sources = _learn_phases(cfg, cell, model, st, override_certificate, seed, progress, valves)
    _joint(cfg, cell, model, cycle, st, sources, initial, n_iter, override_certificate, progress,
           valves)  # fmt: skip
    run_trials(cfg, cell, model, cycle, run_dir, "iteration0", pp_cfg.iteration0_trials, progress)
    run_trials(cfg, cell, model, cycle, run_dir, "trials", n_trials, progress)
    from softarm.tasks import pick_and_place_run as pr

    metrics = pr.run_metrics(run_dir, cycle, n_trials, st.seconds, cfg.safety.max_pressure_bar)
    metrics["session_seconds"] = time.perf_counter() - t_session
    choice = run_dir / "return_path" / "choice.json"
    if choice.is_file():  # the return coefficient chosen on the arm (stage return_path)
        metrics["return_path"] = json.loads(choice.read_text())
    report = getattr(cell, "realtime_report", None)  # a cell on a real-time link
    if report is not None:
        metrics["realtime"] = report()  # this session's runs: deadline misses, latencies
    write_json(run_dir / "metrics.json", metrics)
    return metrics


def _learn_phases(
    cfg: Any,
    cell: Cell,
    model: Any,
    st: Stages,
    override: bool,
    seed: int,
    progress: ProgressFactory,
    valves: Any = None,
) -> dict[str, Any]:
    """Stages ``track`` and ``learn_*``; the phases learnt alone as warm-start sources
    (``valves``: the identified rate limits of the constrained update, if any)."""
    from softarm.pipeline.learn import learn_phase
    from softarm.pipeline.track import track

    st.run("track", lambda: save_result(track(cfg, cell, model, seed=seed), st.dir / "track"))
    for task in TASKS:
        work = st.dir / f"learn_{task}"
        again = (work / "learning" / "manifest.jsonl").is_file()

        def go(task: str = task, work: Path = work, again: bool = again) -> None:
            with progress(f"learn {task}", cfg.learning.iterations + 1) as bar:
                res = learn_phase(
                    cfg,
                    cell,
                    model,
                    task,
                    work,
                    resume=again,
                    override_certificate=override,
                    progress=bar,
                    valve_rates=valves,
                )
            save_result(res, work)

        st.run(f"learn_{task}", go)
    return {t: phase_source(cfg, st.dir / f"learn_{t}", t, model) for t in TASKS}


def phase_source(cfg: Any, work: Path, task: str, model: Any) -> Any:
    """The correction learnt for ``task`` alone (its last driver state) as a warm-start source."""
    from softarm.ilc.storage import read_json, read_records
    from softarm.tasks import cycle as cy
    from softarm.tasks import learning as lt

    d = work / "learning"
    recs = read_records(d / "manifest.jsonl")
    if not recs:
        raise RunFailedError(f"learn_{task}: no learning state in {d}")
    state = read_json(d / recs[-1]["state"], expect_sha256=recs[-1]["sha256"])
    traj, _ = lt.task_trajectory(task, model, cfg)
    corr: dict[str, Any] = {a: state["correction"][a] for a in AXES}
    if len(corr["alpha"]) != traj.n_samples:
        raise RunFailedError(f"learn_{task}: correction length differs from the task (config?)")
    anchor = cy.ANCHORS[task]
    return cy.PhaseSource(
        traj, corr, anchor, cy.lead_samples(traj, anchor, lt.preroll_samples(traj))
    )


def _joint(
    cfg: Any,
    cell: Cell,
    model: Any,
    cycle: Any,
    st: Stages,
    sources: Any,
    initial: Any,
    n_iter: int,
    override: bool,
    progress: ProgressFactory,
    valves: Any = None,
) -> None:
    """Stage ``joint``: resumes the driver; more ``n_iter`` than before continues learning."""
    from softarm.control.trial_gain import resume_note, save_reference
    from softarm.pipeline.cycle_trial import cycle_trial
    from softarm.pipeline.release import release_timing, timing_record
    from softarm.results import write_json
    from softarm.tasks import pick_and_place_run as pr

    jdir = st.dir / "joint"
    if (st.dir / "trials" / "manifest.jsonl").is_file() and _joint_iterations(jdir) < n_iter:
        raise UserError(
            f"--iterations {n_iter}: the trials of this run used the correction of "
            f"{_joint_iterations(jdir)} joint iterations; learn further in a new run with "
            f"--warm-start-from {st.dir}"
        )

    def go() -> None:
        from softarm.pipeline.mass_calibration import load_calibration

        timing = release_timing(cfg)
        gain_ref = _gain_reference(cfg, jdir)  # saved per completed iteration, resumed
        save = start = None
        if gain_ref is not None:

            def save(done: int) -> None:
                save_reference(jdir / GAIN_REFERENCE, gain_ref, done)

            def start(done: int) -> None:  # a resumed learning: was it saved with the state?
                if note := resume_note(jdir / GAIN_REFERENCE, done):
                    st.echo(note)

        trial = cycle_trial(
            cfg, cell, model, cycle, mass_calibration=load_calibration(st.dir),
            release_timing=timing, gain_reference=gain_ref,
        )  # fmt: skip
        with progress("joint learning", n_iter + 1) as bar:
            try:
                m = pr.joint_learning(
                    jdir, cfg, model, trial, sources, n_iter, override, bar, initial=initial,
                    valve_rates=valves, after_step=save, on_start=start,
                )  # fmt: skip
            except pr.CertificateRefused as exc:
                raise UserError(str(exc)) from None
            except RuntimeError as exc:
                raise RunFailedError(str(exc)) from None
        if timing is not None:  # the estimate the trials use (fixed)
            write_json(jdir / "release_timing.json", timing_record(timing))
        pr.joint_figures(jdir, cycle, m)

    st.run("joint", go, mark=False)


def _gain_reference(cfg: Any, jdir: Path, frozen: bool = False) -> Any:
    """The trial-gain reference saved in ``jdir``, continued or ``frozen`` (a fresh one if none;
    None when ``control.trial_gain_max_rel`` is 0); a damaged file is a :class:`UserError`."""
    from softarm.control.trial_gain import load_reference

    try:
        return load_reference(jdir / GAIN_REFERENCE, cfg.control.trial_gain_max_rel, frozen=frozen)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _joint_iterations(jdir: Path) -> int:
    from softarm.results import read_manifest

    return len(read_manifest(jdir / "iterations.jsonl")) - 1


def run_trials(
    cfg: Any,
    cell: Cell,
    model: Any,
    cycle: Any,
    run_dir: Path,
    kind: str,
    n: int,
    progress: ProgressFactory = no_progress,
) -> list[dict[str, Any]]:
    """``n`` consecutive cycles into ``run_dir/kind/manifest.jsonl`` (those there are kept).

    ``kind`` ``iteration0`` runs without correction, ``trials`` with the learnt one
    (``run_dir/joint/learnt_correction.json``) and, with the mass unknown, the measured landing
    residual (``run_dir/joint/eject_landing.json``, :mod:`softarm.tasks.eject_landing`). Each
    trial's signals go to ``run_dir/kind/signals/trial_IIII.h5`` on a real-time backend (with
    the per-step link timing) or with ``pick_and_place.trial_signals``.
    """
    from softarm.pipeline.cycle_trial import cycle_trial
    from softarm.tasks import pick_and_place_run as pr

    corr = None if kind == "iteration0" else pr.learnt_correction(run_dir / "joint")
    first = pr.ITER0_INDEX if kind == "iteration0" else pr.TRIAL_INDEX
    from softarm.results import read_manifest

    manifest = run_dir / kind / "manifest.jsonl"
    backend = cell.backend(with_object=True)
    arm = CellState(cell, backend, run_dir / kind / "cell_state.json")
    settled = arm.restore(len([r for r in read_manifest(manifest) if "trial" in r]))
    from softarm.pipeline.mass_calibration import load_calibration
    from softarm.pipeline.release import release_timing
    from softarm.tasks.eject_landing import load_landing_residual

    learnt = None if kind == "iteration0" else load_landing_residual(run_dir / "joint")
    residual: Any = learnt
    on_trial = None
    if learnt is not None and cfg.pick_and_place.eject_residual_from_trials:
        from softarm.tasks.eject_landing import UpdatedLandingResidual

        updated = UpdatedLandingResidual(learnt, read_manifest(manifest))
        residual, on_trial = updated, updated.add  # each trial's own residual joins the samples
    timing = release_timing(cfg, run_dir / "joint" / "release_timing.json")
    # the trials keep the gain the correction was learnt at (their holds are not added)
    gain_ref = None if kind == "iteration0" else _gain_reference(cfg, run_dir / "joint", True)
    trial = cycle_trial(
        cfg, cell, model, cycle, backend, settled, mass_calibration=load_calibration(run_dir),
        eject_residual=residual, release_timing=timing, gain_reference=gain_ref,
    )  # fmt: skip
    with progress(kind, n) as bar:

        def done(k: int, total: int) -> None:
            arm.save(k)
            bar(k, total)

        realtime = bool(getattr(backend, "realtime", False))
        signals = (
            run_dir / kind / "signals" if realtime or cfg.pick_and_place.trial_signals else None
        )
        return pr.trials_stage(manifest, trial, corr, n, first, done, signals, on_trial)


def resampled_correction(source: Path, cycle: Any) -> dict[str, Any]:
    """The joint correction learnt in run ``source`` mapped onto ``cycle`` phase by phase
    (:func:`softarm.tasks.cycle.resample`); ``source``'s cycle is rebuilt from its
    ``config.yaml``.

    Raises
    ------
    UserError
        If ``source`` holds no learnt joint correction or its length is not its cycle's.
    """
    from softarm.config import ConfigError, load_stack_config
    from softarm.tasks import cycle as cy
    from softarm.tasks import pick_and_place_run as pr

    try:
        old_cfg = load_stack_config(source / "config.yaml", other_sections=("twin",))
        corr = pr.learnt_correction(source / "joint")
    except (OSError, ValueError, KeyError, ConfigError) as exc:
        msg = f"--warm-start-from: {source}: no learnt joint correction ({exc})"
        raise UserError(msg) from None
    pp_old = old_cfg.pick_and_place
    old = cy.build_cycle(
        pp_old,
        cy.object_mass_kg(old_cfg),
        old_cfg.arm.pbar_range_bar,
        dt_s=old_cfg.timing.outer_dt_s,
    )
    old = old.with_preroll(pp_old.preroll_s)
    if any(len(u) != old.trajectory.n_samples for u in corr.values()):
        raise UserError(f"--warm-start-from: {source}: correction length differs from its cycle")
    return {a: cy.resample(u, old.trajectory, cycle.trajectory) for a, u in corr.items()}
