"""Command-line interface: parse -> load config -> build -> run -> save. Thin on purpose.

Exit codes: 0 success, 2 bad input (config, option value, data file, existing run directory),
3 the run failed (unsafe command, backend fault), 130 interrupted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from softarm.cli_common import (
    ConfigOpt,
    ForceOpt,
    OutOpt,
    RunFailedError,
    SeedOpt,
    SetOpt,
    UserError,
    echo_metrics,
    finish_run,
    guarded,
    setup_run,
)
from softarm.cli_identify import register as _register_identify
from softarm.cli_learn import register as _register_learn
from softarm.cli_pick_place import register as _register_pick_place
from softarm.cli_track import register as _register_track
from softarm.results import write_json

app = typer.Typer(
    help="softarm: control stack of a spherical soft robotic arm (Delta Representation, LPV "
    "identification, gain-scheduled control, norm-optimal ILC, pick-and-place) with a simulated "
    "arm.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.command()
def lissajous(
    out: OutOpt = Path("runs/lissajous"),
    force: ForceOpt = False,
    seed: SeedOpt = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Decoupling validation (paper Fig. 3): open-loop Lissajous inputs in (Δp_α, Δp_β) at fixed
    p̄, the input path beside the measured angle path; cross-coupling and repeatability."""

    def go() -> None:
        from softarm.backends.sim import SimBackend
        from softarm.experiments.lissajous import run_lissajous
        from softarm.plots import lissajous_figure, save_figure, time_series_figure
        from softarm.results import save_signals
        from softarm.runner import sim_observer

        cfg, run_dir = setup_run(out, force, seed, config, set_)
        backend = SimBackend(cfg, seed=seed)
        log, metrics, sig = run_lissajous(
            backend, cfg.experiments.lissajous, observer=sim_observer(backend)
        )
        steps = round(sig.period_s * backend.clock.outer_rate_hz)
        save_signals(run_dir / "signals.h5", log, {"experiment": "lissajous", "seed": seed})
        save_figure(lissajous_figure(log, metrics, steps), run_dir / "figures" / "lissajous.png")
        save_figure(
            time_series_figure(log, "Lissajous experiment"), run_dir / "figures" / "signals.png"
        )
        metrics = {k: v for k, v in metrics.items() if k != "paths_deg"}
        write_json(run_dir / "metrics.json", metrics)
        finish_run(run_dir)
        typer.echo(f"lissajous: wrote {run_dir}")
        echo_metrics(metrics, ["cross_coupling", "repeatability_deg", "gain_deg_per_bar"])

    guarded(go)


@app.command()
def bench(
    out: OutOpt = Path("runs/bench"),
    force: ForceOpt = False,
    seed: SeedOpt = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    duration_s: Annotated[
        float, typer.Option(min=1.0, max=600.0, help="Simulated seconds per trial.")
    ] = 20.0,
    batch_size: Annotated[int, typer.Option(min=1, max=4096, help="Arms in the batch.")] = 64,
    repeats: Annotated[int, typer.Option(min=1, max=50, help="Repeats (median reported).")] = 5,
    peer: Annotated[bool, typer.Option(help="Also time the soft-robotic-arm MuJoCo twin.")] = True,
) -> None:
    """Speed of the twin: real-time factor of one closed-loop trial (1 kHz pressure loops under
    50 Hz setpoint steps) and the aggregate real-time factor of a batch of arms."""

    def go() -> None:
        from softarm.bench import run_benchmarks

        cfg, run_dir = setup_run(out, force, seed, config, set_)
        metrics = run_benchmarks(cfg, seed, duration_s, batch_size, repeats, peer)
        write_json(run_dir / "metrics.json", metrics)
        finish_run(run_dir)
        typer.echo(f"bench: wrote {run_dir}")
        echo_metrics(
            metrics,
            [
                "single_trial_real_time_factor",
                "batch_real_time_factor",
                "batch_size",
                "peer_real_time_factor",
                "peer_status",
            ],
        )

    guarded(go)


@app.command()
def faults(
    out: OutOpt = Path("runs/faults"),
    force: ForceOpt = False,
    seed: SeedOpt = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    model: Annotated[
        Path | None,
        typer.Option(help="Identified model (JSON) for the task rows; default: identify first."),
    ] = None,
) -> None:
    """Run the fault matrix on the simulated arm: per fault the expected and the observed
    reaction and the time to it (dropouts, frozen frames, NaN, flips, angle limit, stuck valve,
    leak, wrong gain, controller exception, SIGKILL during learning)."""

    def go() -> None:
        from softarm.backends.fault_matrix import run_matrix, summarise
        from softarm.cli_identify import identify_on_twin
        from softarm.model.lpv import LPVModel, ModelFileError

        cfg, run_dir = setup_run(out, force, seed, config, set_)
        if model is not None:
            try:
                lpv = LPVModel.load(model)
            except (OSError, ModelFileError) as exc:
                raise UserError(f"--model {model}: {exc}") from None
        else:
            lpv = identify_on_twin(cfg, seed, run_dir / "identify")

        def show(r: object) -> None:
            row = r.__dict__
            mark = "ok  " if row["handled"] else "FAIL"
            typer.echo(f"  {mark} {row['fault']} ({row['target']}): {row['observed']}")

        metrics = summarise(run_matrix(cfg, seed, on_row=show, model=lpv))
        write_json(run_dir / "metrics.json", metrics)
        finish_run(run_dir)
        typer.echo(f"faults: wrote {run_dir}")
        echo_metrics(
            metrics,
            ["faults_injected", "faults_handled", "max_pressure_bar", "non_finite_commands"],
        )
        if metrics["faults_handled"] != metrics["faults_injected"]:
            raise RunFailedError("some faults were not handled as expected (see above)")

    guarded(go)


# --- commands defined in their own modules register here ---------------------------------------
from softarm.cli_report import register as _register_report  # noqa: E402

_register_report(app)
_register_identify(app)
_register_track(app)
_register_learn(app)
_register_pick_place(app)


def main() -> None:  # pragma: no cover - console entry
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
