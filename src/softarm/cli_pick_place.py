"""``softarm pick-and-place``: the paper's application on the twin, end to end (Sec. VI-B).

Stages (each marked in ``RUN/manifest.jsonl`` when done, so ``--resume`` skips it):
``lissajous``, ``identify`` (skipped with ``--model``), ``track``, ``learn_pick``,
``learn_carry``, ``learn_return`` (the existing commands, run into sub-directories), ``joint``
(warm start from the three phases, then joint learning over the cycle with the object; each
iteration is a real trial, failed picks are bad trials), ``iteration0`` (trials without any
learning), ``trials`` (N consecutive cycles with the learnt correction; one manifest line each in
``RUN/trials/manifest.jsonl``), then ``metrics.json``.

A changed cycle is relearnt from the nearest learnt one: ``--warm-start-from RUN`` takes RUN's
joint correction (``RUN/joint/learnt_correction.json``, on RUN's cycle rebuilt from
``RUN/config.yaml``), resamples it phase by phase onto this cycle
(:func:`softarm.tasks.cycle.resample`) and starts the joint learning there instead of the warm
start from the phases; ``track`` and ``learn_*`` are then skipped. ``--cycle-s X`` time-scales
the cycle to a period of X s (``pick_and_place.time_scale = X / cycle_s``).

The twin's tray and box are placed where ``pick_and_place`` says (``twin.scene`` follows the
task's locations and object mass); success is judged from the twin's ground truth here, in the
simulation layer, never in :mod:`softarm.tasks`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from types import TracebackType
from typing import Annotated, Any

import typer

from softarm.cell import SimCell, cell_config
from softarm.cli_common import (
    ConfigOpt,
    ForceOpt,
    OutOpt,
    RunFailedError,
    SeedOpt,
    SetOpt,
    UserError,
    finish_run,
    guarded,
)

TASKS = ("pick", "carry", "return")

TrialsOpt = Annotated[
    int | None, typer.Option("--trials", min=0, max=100000, help="Trials after learning.")
]
ModelOpt = Annotated[
    Path | None, typer.Option("--model", help="Identified model (JSON); skips identification.")
]
ItersOpt = Annotated[
    int | None,
    typer.Option("--iterations", min=0, max=500, help="Joint iterations (default: config, 33)."),
]
CycleOpt = Annotated[
    float | None,
    typer.Option("--cycle-s", min=0.5, max=60.0, help="Time-scale the cycle to this period [s]."),
]
FromOpt = Annotated[
    Path | None,
    typer.Option("--warm-start-from", help="Relearn from this run's joint correction, resampled."),
]


class _Bar:
    """Progress bar on stderr whose ``__call__(done, total)`` moves it to ``done``."""

    def __init__(self, label: str, total: int) -> None:
        self._cm = typer.progressbar(length=max(total, 1), label=label, file=sys.stderr)
        self._pos = 0

    def __enter__(self) -> _Bar:
        self._bar = self._cm.__enter__()
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._cm.__exit__(t, e, tb)

    def __call__(self, done: int, total: int) -> None:
        if done > self._pos:
            self._bar.update(done - self._pos)
            self._pos = done


class Pipeline:
    """State shared by the stages of one run directory."""

    def __init__(
        self, run_dir: Path, cfg: Any, seed: int, config: Path | None, set_: list[str] | None
    ) -> None:
        from softarm.results import read_manifest

        self.dir = run_dir
        self.cfg = cfg
        self.seed = seed
        self.config = config
        self.set_ = set_
        self.manifest = run_dir / "manifest.jsonl"
        self.done = {
            r["stage"]: r for r in read_manifest(self.manifest) if r.get("event") == "stage_done"
        }

    def stage(self, name: str, fn: Any) -> Any:
        """Run stage ``name`` unless a previous session completed it; record its duration."""
        from softarm.results import append_manifest

        if name in self.done:
            typer.echo(f"pick-and-place: {name} done before, skipped")
            return None
        typer.echo(f"pick-and-place: {name} …")
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        rec = {"event": "stage_done", "stage": name, "seconds": dt}
        append_manifest(self.manifest, rec)
        self.done[name] = rec
        return out

    def seconds(self) -> dict[str, float]:
        return {k: float(v["seconds"]) for k, v in self.done.items()}


def _sub(name: str, pipe: Pipeline, fn: Any, **kw: Any) -> None:
    """Run an existing command function into ``RUN/name`` (fresh, or resumed for learn)."""
    out = pipe.dir / name
    fn(out=out, seed=pipe.seed, config=pipe.config, set_=pipe.set_, **kw)


def _phase_source(pipe: Pipeline, task: str, lpv: Any) -> Any:
    from softarm.ilc.storage import read_json, read_records
    from softarm.tasks import cycle as cy
    from softarm.tasks import learning as lt

    d = pipe.dir / f"learn_{task}" / "learning"
    recs = read_records(d / "manifest.jsonl")
    if not recs:
        raise RunFailedError(f"learn_{task}: no learning state in {d}")
    state = read_json(d / recs[-1]["state"], expect_sha256=recs[-1]["sha256"])
    traj, _ = lt.task_trajectory(task, lpv, pipe.cfg)
    corr = {a: state["correction"][a] for a in ("alpha", "beta")}
    if len(corr["alpha"]) != traj.n_samples:
        raise RunFailedError(f"learn_{task}: correction length differs from the task (config?)")
    anchor = cy.ANCHORS[task]
    lead = cy.lead_samples(traj, anchor, lt.preroll_samples(traj))
    return cy.PhaseSource(traj, corr, anchor, lead)


def _scaled_overrides(config: Path | None, set_: list[str] | None, cycle_s: float | None) -> Any:
    """``set_`` plus ``pick_and_place.time_scale`` giving the period ``cycle_s`` (if given)."""
    from softarm.config import load_config

    if cycle_s is None:
        return set_
    base = load_config(config, set_ or []).pick_and_place.cycle_s
    return [*(set_ or []), f"pick_and_place.time_scale={cycle_s / base!r}"]


def _learn_phases(
    pipe: Pipeline, model_path: Path, lpv: Any, override_certificate: bool
) -> dict[str, Any]:
    """Stages ``track`` and ``learn_*``; the phases learnt alone as warm-start sources."""
    from softarm.cli_learn import learn
    from softarm.cli_track import track

    pipe.stage("track", lambda: _sub("track", pipe, track, model=model_path, force=True, both=True))
    for task in TASKS:
        name = f"learn_{task}"
        again = (pipe.dir / name / "learning" / "manifest.jsonl").is_file()
        pipe.stage(
            name,
            lambda task=task, name=name, again=again: _sub(
                name, pipe, learn, task=task, model=model_path, resume=again,
                force=not again, override_certificate=override_certificate, iterations=None,
            ),
        )  # fmt: skip
    return {t: _phase_source(pipe, t, lpv) for t in TASKS}


def resampled_correction(source: Path, cycle: Any) -> dict[str, Any]:
    """The joint correction learnt in run ``source`` mapped onto ``cycle`` (pre-rolled).

    Raises
    ------
    UserError
        If ``source`` holds no learnt joint correction or its length is not its cycle's.
    """
    from softarm.config import ConfigError, load_config
    from softarm.tasks import cycle as cy
    from softarm.tasks import pick_and_place_run as pr

    try:
        old_cfg = load_config(source / "config.yaml")
        corr = pr.learnt_correction(source / "joint")
    except (OSError, ValueError, KeyError, ConfigError) as exc:
        msg = f"--warm-start-from: {source}: no learnt joint correction ({exc})"
        raise UserError(msg) from None
    old = cy.build_cycle(
        old_cfg.pick_and_place, cy.object_mass_kg(old_cfg), old_cfg.arm.pbar_range_bar
    ).with_preroll(old_cfg.pick_and_place.preroll_s)
    if any(len(u) != old.trajectory.n_samples for u in corr.values()):
        raise UserError(f"--warm-start-from: {source}: correction length differs from its cycle")
    new = cycle.trajectory
    return {a: cy.resample(u, old.trajectory, new) for a, u in corr.items()}


def pick_and_place(
    trials: TrialsOpt = None,
    out: OutOpt = Path("runs/pick_and_place"),
    model: ModelOpt = None,
    iterations: ItersOpt = None,
    cycle_s: CycleOpt = None,
    warm_start_from: FromOpt = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in --out.")] = False,
    override_certificate: Annotated[
        bool, typer.Option("--override-certificate", help="Learn even if not certified.")
    ] = False,
    force: ForceOpt = False,
    seed: SeedOpt = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """The pick-and-place application (paper Sec. VI-B): identify, design, learn the phases, warm
    start, learn the whole cycle jointly with the object, then N consecutive physical trials."""
    guarded(
        lambda: run_pipeline(
            trials, out, model, iterations, resume, override_certificate, force, seed, config,
            _scaled_overrides(config, set_, cycle_s), warm_start_from,
        )
    )  # fmt: skip


def run_pipeline(
    trials: int | None,
    out: Path,
    model: Path | None,
    iterations: int | None,
    resume: bool,
    override_certificate: bool,
    force: bool,
    seed: int,
    config: Path | None,
    set_: list[str] | None,
    warm_start_from: Path | None = None,
) -> dict[str, Any]:
    """The whole pipeline (see the module docstring); returns the metrics written."""
    from softarm.cli import lissajous
    from softarm.cli_common import setup_run
    from softarm.cli_identify import identify
    from softarm.config import config_to_dict, load_config
    from softarm.control.trajectories import TrajectoryError, TrajectoryLimits
    from softarm.model.lpv import LPVModel, ModelFileError
    from softarm.results import prepare_run_dir, write_config
    from softarm.tasks import cycle as cy

    t_session = time.perf_counter()
    if model is not None and not model.is_file():
        raise UserError(f"--model: {model} does not exist")
    if warm_start_from is not None and not (warm_start_from / "joint").is_dir():
        raise UserError(f"--warm-start-from: {warm_start_from} holds no joint learning")
    if resume and not (out / "manifest.jsonl").is_file():
        raise UserError(f"--resume: {out} holds no pick-and-place run")
    if resume:
        cfg = load_config(config, set_ or [])
        prepare_run_dir(out, resume=True)
        run_dir = out
    else:
        cfg, run_dir = setup_run(out, force, seed, config, set_)
    write_config(run_dir / "config.yaml", config_to_dict(cell_config(cfg)))
    pp_cfg = cfg.pick_and_place
    n_trials = pp_cfg.trials if trials is None else trials
    n_iter = pp_cfg.joint_iterations if iterations is None else iterations
    lo, hi = cfg.arm.pbar_range_bar
    try:
        cycle0 = cy.build_cycle(pp_cfg, cy.object_mass_kg(cfg), (lo, hi))
    except TrajectoryError as exc:
        raise UserError(f"pick_and_place: {exc}") from None
    pipe = Pipeline(run_dir, cfg, seed, config, set_)

    pipe.stage("lissajous", lambda: _sub("lissajous", pipe, lissajous, force=True))
    model_path = run_dir / "identify" / "model.json"
    if model is None:
        pipe.stage("identify", lambda: _sub("identify", pipe, identify, force=True))
    else:
        model_path = model
    try:
        lpv = LPVModel.load(model_path)
    except ModelFileError as exc:
        raise UserError(f"--model: {exc}") from None
    try:
        limits = TrajectoryLimits(p_max_bar=cfg.safety.max_pressure_bar)
        cy.check_cycle(cycle0, lpv, limits)
    except TrajectoryError as exc:
        raise UserError(f"pick_and_place: cycle fails the trajectory checks: {exc}") from None
    from softarm.tasks import pick_and_place_run as pr

    cycle = cycle0.with_preroll(pp_cfg.preroll_s)
    initial, sources = None, None
    if warm_start_from is not None:
        initial = resampled_correction(warm_start_from, cycle)
    else:
        sources = _learn_phases(pipe, model_path, lpv, override_certificate)
    jdir = run_dir / "joint"

    def joint() -> None:
        twin = SimCell(pipe.cfg, pipe.seed, lpv, cycle)
        with _Bar("joint learning", n_iter + 1) as bar:
            try:
                m = pr.joint_learning(
                    jdir, cfg, lpv, twin.trial, sources, n_iter, override_certificate, bar,
                    initial=initial,
                )  # fmt: skip
            except pr.CertificateRefused as exc:
                raise UserError(str(exc)) from None
            except RuntimeError as exc:
                raise RunFailedError(str(exc)) from None
        pr.joint_figures(jdir, cycle, m)

    def trials_of(kind: str, n: int, first: int, corr: Any) -> None:
        twin = SimCell(pipe.cfg, pipe.seed, lpv, cycle)
        with _Bar(kind, n) as bar:
            pr.trials_stage(run_dir / kind / "manifest.jsonl", twin.trial, corr, n, first, bar)

    pipe.stage("joint", joint)
    pipe.stage(
        "iteration0",
        lambda: trials_of("iteration0", pp_cfg.iteration0_trials, pr.ITER0_INDEX, None),
    )
    pipe.stage(
        "trials",
        lambda: trials_of("trials", n_trials, pr.TRIAL_INDEX, pr.learnt_correction(jdir)),
    )
    from softarm.results import write_json

    metrics = pr.run_metrics(run_dir, cycle, n_trials, pipe.seconds())
    metrics["session_seconds"] = time.perf_counter() - t_session
    write_json(run_dir / "metrics.json", metrics)
    finish_run(run_dir, trials=metrics["trials"], successes=metrics["successes"])
    typer.echo(f"pick-and-place: wrote {run_dir}")
    typer.echo(
        f"  {metrics['successes']}/{metrics['trials']} successes after learning "
        f"(failures {metrics['failures']}), iteration 0: "
        f"{metrics['iteration0_success_rate']}, (E) max error "
        f"{metrics['eject_max_error_deg']} deg, pipeline {metrics['pipeline_seconds']:.0f} s"
    )
    return metrics


def register(app: typer.Typer) -> None:
    """Add the ``pick-and-place`` command to ``app``."""
    app.command("pick-and-place")(pick_and_place)
