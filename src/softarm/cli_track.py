"""``softarm track``: closed-loop tracking on the twin (paper Sec. V-A, Fig. 7).

Runs the trajectory with the load mounted and the controller scheduled on it, and without load;
checks stability over the scheduled grid with the identified model; compares the nominal
closed-loop model with a closed-loop stepped sine. Without ``--model`` a default identification
runs first and its model is saved in the run directory.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from softarm.cli_common import (
    ConfigOpt,
    ForceOpt,
    OutOpt,
    SeedOpt,
    SetOpt,
    UserError,
    echo_metrics,
    finish_run,
    guarded,
)

TrajOpt = Annotated[
    str, typer.Option("--trajectory", help="carry, return, or a waypoint file (.yaml/.toml/.json).")
]
MassOpt = Annotated[
    float | None,
    typer.Option("--mass", min=0.0, max=1.0, help="Load [kg] (default: arm.load_mass_kg)."),
]
ModelOpt = Annotated[
    Path | None, typer.Option("--model", help="Identified model (JSON); default: identify first.")
]


def _identify(cfg: Any, seed: int, run_dir: Path) -> Any:
    """Default identification on the twin into ``run_dir/identify``; the model is also saved
    as ``run_dir/model.json``."""
    from softarm.cli_identify import identify_on_twin

    model = identify_on_twin(cfg, seed, run_dir / "identify")
    model.save(run_dir / "model.json")
    return model


def track(
    trajectory: TrajOpt = "carry",
    mass: MassOpt = None,
    model: ModelOpt = None,
    out: OutOpt = Path("runs/track"),
    force: ForceOpt = False,
    seed: SeedOpt = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    both: Annotated[
        bool, typer.Option("--both/--load-only", help="Also run without load (paper Fig. 7).")
    ] = True,
    closed_loop_sine: Annotated[
        bool, typer.Option(help="Closed-loop stepped sine against the nominal model.")
    ] = True,
) -> None:
    """Closed-loop α/β tracking on the twin with and without the load (paper Fig. 7), stability
    over the (p̄, m) grid and the nominal closed-loop model the learning uses."""

    def go() -> None:
        from softarm.backends.sim import SimBackend
        from softarm.cli_common import setup_run
        from softarm.control.trajectories import TrajectoryError
        from softarm.model.lpv import LPVModel, ModelFileError
        from softarm.plots import save_figure
        from softarm.results import save_signals, write_json
        from softarm.runner import sim_observer
        from softarm.tasks import track_experiment as te
        from softarm.tasks import track_plots as tp

        if model is not None and not model.is_file():
            raise UserError(f"--model: {model} does not exist")
        cfg, run_dir = setup_run(out, force, seed, config, set_)
        try:
            lpv = LPVModel.load(model) if model is not None else _identify(cfg, seed, run_dir)
        except ModelFileError as exc:
            raise UserError(f"--model: {exc}") from None
        m = cfg.arm.load_mass_kg if mass is None else mass
        try:
            traj = te.build_trajectory(trajectory, m, lpv, cfg)
        except TrajectoryError as exc:
            raise UserError(f"--trajectory: {exc}") from None
        fb = te.feedback_config(cfg, lpv)

        def make_backend(load_kg: float) -> SimBackend:
            b = SimBackend(cfg, seed=seed)
            b.mount_load(load_kg)
            return b

        results = te.run_cases(make_backend, lpv, fb, traj, m, cfg, sim_observer, both)
        metrics: dict[str, Any] = {
            "trajectory": trajectory,
            "mass_kg": m,
            "kappa": {"alpha": fb.kappa_alpha, "beta": fb.kappa_beta},
            "crossover_rad_s": cfg.control.crossover_rad_s,
        }
        for i, (case, res) in enumerate(results.items()):
            suffix = "_no_load" if case == "no load" else "_with_load"
            cm = res.metrics()
            for key in ("rms_error_deg", "max_error_deg"):
                metrics[key + suffix] = cm[key]
            metrics["invalid_frames" + suffix] = cm["invalid_frames"]
            metrics["nonfinite_commands" + suffix] = cm["nonfinite_commands"]
            save_signals(run_dir / f"signals{suffix}.h5", res.log, {"case": case, "seed": seed})
            if i == len(results) - 1:  # headline: the loaded run (the last one)
                metrics["rms_error_deg"] = cm["rms_error_deg"]
                metrics["max_error_deg"] = cm["max_error_deg"]
        metrics["paper_iteration0_with_load"] = te.PAPER_ITERATION0_WITH_LOAD
        title = f"Tracking, trajectory {trajectory}, feedback only (ILC iteration 0)"
        save_figure(tp.tracking_figure(results, title), run_dir / "figures" / "tracking.png")

        delay = te.delay_samples(cfg)
        stab = te.stability_summary(lpv, fb, delay)
        stab0 = te.stability_summary(lpv, fb, 0)
        metrics["stability"] = {**stab["summary"], "without_delay": stab0["summary"]}
        save_figure(tp.stability_figure(stab["rows"], delay), run_dir / "figures" / "stability.png")

        if closed_loop_sine:
            cmp = te.compare_closed_loop(make_backend, lpv, fb, cfg)
            metrics.update(te.closed_loop_metrics(cmp))
            fig = tp.closed_loop_figure(
                {a: f.freq_hz for a, f in cmp.measured.items()},
                {a: f.T for a, f in cmp.measured.items()},
                cmp.models,
            )
            save_figure(fig, run_dir / "figures" / "closed_loop_model.png")
        write_json(run_dir / "metrics.json", metrics)
        finish_run(run_dir)
        typer.echo(f"track: wrote {run_dir}")
        echo_metrics(
            metrics,
            [
                "rms_error_deg_no_load",
                "max_error_deg_no_load",
                "rms_error_deg_with_load",
                "max_error_deg_with_load",
                "closed_loop_model_max_rel_error",
            ],
        )
        typer.echo(f"  stable over the grid: {metrics['stability']['all_stable']}")

    guarded(go)


def register(app: typer.Typer) -> None:
    """Add the ``track`` command to ``app``."""
    app.command("track")(track)
