"""``softarm learn``: serial norm-optimal ILC on the twin (paper Sec. V-B, VI-A, Figs. 8 and 9).

One trial = a reset of the twin (new trial index, viscoelastic state kept) + the closed-loop
tracking policy with the current correction. Before learning, the certificate (ρ, σ_max of
Q − L·P over the LPV grid and the identified model's uncertainty) must pass, unless
``--override-certificate``. After learning, the final correction is repeated
``learning.repeats`` times to measure the non-repetitive floor.

Run directory: ``config.yaml``, ``provenance.json``, ``model.json`` (when identified here),
``certificate.json``, ``learning/`` (driver state, manifest), ``trials/iter_NNNNN.json``,
``metrics.json``, ``figures/{iterations,convergence}.png``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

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

TaskOpt = Annotated[str, typer.Option("--task", help="carry, return or pick.")]
ItersOpt = Annotated[
    int | None,
    typer.Option("--iterations", min=1, max=500, help="Learning updates (default: config)."),
]
ModelOpt = Annotated[
    Path | None, typer.Option("--model", help="Identified model (JSON); default: identify first.")
]
FLOOR_INDEX = 100_000  # trial indices of the floor repeats (distinct from every iteration)


def _setup(out: Path, force: bool, resume: bool, seed: int, config: Any, set_: Any) -> Any:
    from softarm.cli_common import setup_run
    from softarm.config import config_to_dict, load_config
    from softarm.results import prepare_run_dir, provenance, write_config, write_json

    if not resume:
        return setup_run(out, force, seed, config, set_)
    cfg = load_config(config, set_ or [])
    run_dir = prepare_run_dir(out, resume=True)
    write_config(run_dir / "config_resume.yaml", config_to_dict(cfg))
    write_json(run_dir / "provenance_resume.json", provenance(seed, sys.argv))
    return cfg, run_dir


def learn(
    task: TaskOpt = "carry",
    iterations: ItersOpt = None,
    model: ModelOpt = None,
    out: OutOpt = Path("runs/learn"),
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in --out.")] = False,
    override_certificate: Annotated[
        bool, typer.Option("--override-certificate", help="Learn even if not certified.")
    ] = False,
    force: ForceOpt = False,
    seed: SeedOpt = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Norm-optimal serial ILC on the twin (carry with load, return, pick = axial approach)."""

    def go() -> None:

        from softarm.backends.sim import SimBackend
        from softarm.cli_track import _identify
        from softarm.ilc import AxisProblem, DriverConfig, LearningAborted, LearningDriver
        from softarm.model.lpv import LPVModel, ModelFileError
        from softarm.model.params import AXES
        from softarm.results import write_json
        from softarm.runner import sim_observer
        from softarm.tasks import learning as lt
        from softarm.tasks import track_experiment as te

        if task not in lt.TASKS:
            raise UserError(f"--task: {task!r} is not one of {', '.join(lt.TASKS)}")
        if model is not None and not model.is_file():
            raise UserError(f"--model: {model} does not exist")
        cfg, run_dir = _setup(out, force, resume, seed, config, set_)
        ls = cfg.learning
        n_iter = ls.iterations if iterations is None else iterations
        saved = run_dir / "model.json"
        try:
            if model is not None:
                lpv = LPVModel.load(model)
            elif resume and saved.is_file():
                lpv = LPVModel.load(saved)
            else:
                typer.echo("learn: no --model given, identifying the twin first")
                lpv = _identify(cfg, seed, run_dir)
        except ModelFileError as exc:
            raise UserError(f"--model: {exc}") from None
        fb = te.feedback_config(cfg, lpv)
        traj, load = lt.task_trajectory(task, lpv, cfg)
        n = traj.n_samples
        nominal = lt.nominal_systems(lpv, fb)
        axes: dict[str, AxisProblem] = {}
        certs: dict[str, Any] = {}
        for a in AXES:
            w = lt.make_weights(n, fb.dt_s, ls)
            ref = lt.lifted_reference(traj, a)
            dense = lt.make_solver(nominal[a], w, "dense")
            plants = {"nominal": nominal[a], **lt.certificate_plants(lpv, fb, a, ls)}
            certs[a] = lt.certify_axis(dense, plants, ref)  # type: ignore[arg-type]
            solver = dense if ls.solver == "dense" else lt.make_solver(nominal[a], w, ls.solver)
            axes[a] = AxisProblem(ref[0], solver)
        cert = lt.certificate_summary(certs, "nominal")
        write_json(
            run_dir / "certificate.json",
            {**cert, "plants": {a: c.summary() for a, c in certs.items()}},
        )
        typer.echo(
            "certificate: worst spectral radius "
            + ", ".join(f"{a} {cert['spectral_radius'][a]:.3f}" for a in AXES)
            + f" over {sum(cert['n_plants'].values())} plants"
        )
        if not cert["converges"] and not override_certificate:
            bad = {a: (cert["spectral_radius"][a], cert["worst_plant"][a]) for a in AXES}
            desc = "; ".join(f"{a}: rho={r:.3f} at {p}" for a, (r, p) in bad.items() if r >= 1)
            raise UserError(
                f"certificate failed, learning refused: the iteration cannot converge on every "
                f"certified plant ({desc}); change the learning weights or pass "
                f"--override-certificate (see {run_dir / 'certificate.json'})"
            )

        backend = SimBackend(cfg, seed=seed)
        backend.mount_load(load)

        def reset(sp: Any, settle: float, index: int) -> Any:
            return backend.reset(sp, settle, trial=index, keep_state=True)

        def store(rec: lt.TrialRecord) -> None:
            doc = {**rec.__dict__, "iteration": rec.index}
            write_json(run_dir / "trials" / f"iter_{rec.index:05d}.json", doc)  # NaN → null

        trial = lt.TrackingTrial(
            backend,
            lpv,
            fb,
            traj,
            settle_s=ls.settle_s,
            p_max_bar=cfg.safety.max_pressure_bar,
            reset=reset,
            observer=sim_observer(backend),
            on_trial=store,
        )
        dcfg = DriverConfig(
            n_trials=n_iter + 1,
            correction_bound=math.radians(ls.correction_bound_deg),
            max_masked_fraction=min(0.95, lt.preroll_samples(traj) / n + 0.2),
        )
        try:
            driver = LearningDriver(
                axes,
                trial,
                run_dir / "learning",
                dcfg,
                certs,
                override_certificate=override_certificate,
                resume=resume,
                force=force,
            )
        except FileExistsError as exc:
            raise UserError(f"--out: {exc}") from None
        done = driver.state.trial
        if done:
            typer.echo(f"learn: resuming after iteration {done - 1}")
        with typer.progressbar(length=dcfg.n_trials, label="learning", file=sys.stderr) as bar:
            bar.update(done)
            while driver.state.trial < dcfg.n_trials:
                trial.index = driver.state.trial
                try:
                    driver.step()
                except LearningAborted as exc:
                    raise RunFailedError(f"learning aborted: {exc}") from None
                bar.update(1)
        trial.on_trial = None
        floor = lt.repeat_floor(trial, driver.corrections, ls.repeats, FLOOR_INDEX)
        metrics = _metrics(driver.state.history, floor, cert, task, lpv, n, traj)
        write_json(run_dir / "metrics.json", metrics)
        finish_run(run_dir)
        _figures(run_dir, task, traj, metrics)
        typer.echo(f"learn: wrote {run_dir}")
        for a in AXES:
            r, m = metrics["rms_error_deg"][a], metrics["max_error_deg"][a]
            typer.echo(
                f"  {a}: RMS {r[0]:.3g}° → {r[-1]:.3g}°, max {m[0]:.3g}° → {m[-1]:.3g}°, "
                f"floor {floor['floor_deg'][a]:.3g}°"
            )

    guarded(go)


def _metrics(
    history: list[dict[str, Any]],
    floor: dict[str, Any],
    cert: dict[str, Any],
    task: str,
    model: Any,
    n: int,
    traj: Any,
) -> dict[str, Any]:
    from softarm.model.params import AXES
    from softarm.tasks import learning as lt

    rms = {a: [h["axes"][a]["rms_deg"] if h["valid"] else None for h in history] for a in AXES}
    mx = {a: [h["axes"][a]["max_deg"] if h["valid"] else None for h in history] for a in AXES}
    conv = {k: {a: sum(v[a]) / len(v[a]) for a in AXES} for k, v in floor["repeats"].items()}
    return {
        "task": task,
        "iterations": len(history) - 1,
        "horizon_samples": n,
        "preroll_samples": lt.preroll_samples(traj),
        "rms_error_deg": rms,
        "max_error_deg": mx,
        "valid": [bool(h["valid"]) for h in history],
        "actions": [h.get("action") for h in history],
        "non_repetitive_floor_deg": floor["floor_deg"],
        "non_repetitive_floor_definition": (
            "final correction repeated K times (own disturbances each); per sample the std "
            "(ddof=1) of the measured angle across the K trials; RMS over the task samples"
        ),
        "floor_repeats": floor["repeats"],
        "converged_mean_over_repeats_deg": conv,
        "converged_over_floor": {a: conv["rms_error_deg"][a] / floor["floor_deg"][a] for a in AXES},
        "certificate": cert,
        "paper": lt.PAPER[task],
        "model_source": model.metadata.get("source", "identified") if model.metadata else None,
    }


def _figures(run_dir: Path, task: str, traj: Any, metrics: dict[str, Any]) -> None:
    from softarm.ilc.storage import read_json
    from softarm.plots import save_figure
    from softarm.tasks import learn_plots as lp
    from softarm.tasks import learning as lt

    files = sorted((run_dir / "trials").glob("iter_*.json"))
    valid = [i for i, v in enumerate(metrics["valid"]) if v]
    if not files or not valid:
        return
    first = read_json(run_dir / "trials" / f"iter_{valid[0]:05d}.json")
    last = read_json(run_dir / "trials" / f"iter_{valid[-1]:05d}.json")
    t0 = max(lt.preroll_samples(traj) - 1, 0) * traj.dt_s
    title = f"softarm learn --task {task}: iteration {first['iteration']} vs {last['iteration']}"
    fig = lp.iterations_figure(first, last, t0, title, with_radius=task == "pick")
    save_figure(fig, run_dir / "figures" / "iterations.png")
    fig = lp.convergence_figure(
        metrics["rms_error_deg"],
        metrics["max_error_deg"],
        metrics["non_repetitive_floor_deg"],
        metrics["paper"],
        f"softarm learn --task {task}: error per iteration (log scale)",
    )
    save_figure(fig, run_dir / "figures" / "convergence.png")


def register(app: typer.Typer) -> None:
    """Add the ``learn`` command to ``app``."""
    app.command("learn")(learn)
