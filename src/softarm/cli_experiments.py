"""Commands ``softarm lissajous``, ``softarm bench`` and ``softarm faults`` (thin callers)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from softarm.cli_common import RunFailedError, RunOptions, echo_metrics, experiment, finish_run

ModelOpt = Annotated[
    Path | None,
    typer.Option(help="Identified model (JSON) for the task rows; default: identify first."),
]


@experiment("runs/lissajous")
def lissajous(run: RunOptions) -> None:
    """Decoupling validation (paper Fig. 3): open-loop Lissajous inputs in (Δp_α, Δp_β) at fixed
    p̄, the input path beside the measured angle path; cross-coupling and repeatability."""
    from softarm.pipeline import decouple, save_result

    sim, run_dir = run.setup()
    cfg = sim.stack()
    res = decouple(cfg, run.cell(sim), run.seed)
    save_result(res, run_dir)
    finish_run(run_dir)
    typer.echo(f"lissajous: wrote {run_dir}")
    echo_metrics(res.metrics, ["cross_coupling", "repeatability_deg", "gain_deg_per_bar"])


@experiment("runs/bench", backend=False)
def bench(
    run: RunOptions,
    duration_s: Annotated[
        float, typer.Option(min=1.0, max=600.0, help="Simulated seconds per trial \\[s].")
    ] = 20.0,
    batch_size: Annotated[int, typer.Option(min=1, max=4096, help="Arms in the batch.")] = 64,
    repeats: Annotated[int, typer.Option(min=1, max=50, help="Repeats (median reported).")] = 5,
    peer: Annotated[bool, typer.Option(help="Also time the soft-robotic-arm MuJoCo twin.")] = True,
) -> None:
    """Speed of the twin: real-time factor of one closed-loop trial (1 kHz pressure loops under
    50 Hz setpoint steps) and the aggregate real-time factor of a batch of arms."""
    from softarm.bench import run_benchmarks
    from softarm.results import write_json

    sim, run_dir = run.setup()
    metrics = run_benchmarks(sim, run.seed, duration_s, batch_size, repeats, peer)
    write_json(run_dir / "metrics.json", metrics)
    finish_run(run_dir)
    typer.echo(f"bench: wrote {run_dir}")
    keys = ["single_trial_real_time_factor", "batch_real_time_factor", "batch_size"]
    echo_metrics(metrics, [*keys, "peer_real_time_factor", "peer_status"])


@experiment("runs/faults", backend=False)
def faults(run: RunOptions, model: ModelOpt = None) -> None:
    """Run the fault matrix on the simulated arm: per fault the expected and the observed
    reaction and the time to it (dropouts, frozen frames, NaN, flips, angle limit, stuck valve,
    leak, wrong gain, controller exception, SIGKILL during learning)."""
    from softarm.pipeline import model_or_identify
    from softarm.results import write_json
    from softarm.sim.fault_matrix import run_matrix, summarise

    sim, run_dir = run.setup()
    cfg = sim.stack()
    lpv = model_or_identify(cfg, run.cell(sim), model, run_dir, run.seed)

    def show(r: object) -> None:
        row = r.__dict__
        mark = "ok  " if row["handled"] else "FAIL"
        typer.echo(f"  {mark} {row['fault']} ({row['target']}): {row['observed']}")

    metrics = summarise(run_matrix(sim, run.seed, on_row=show, model=lpv))
    write_json(run_dir / "metrics.json", metrics)
    finish_run(run_dir)
    typer.echo(f"faults: wrote {run_dir}")
    keys = ["faults_injected", "faults_handled", "max_pressure_bar", "non_finite_commands"]
    echo_metrics(metrics, keys)
    if metrics["faults_handled"] != metrics["faults_injected"]:
        raise RunFailedError("some faults were not handled as expected (see above)")


def register(app: typer.Typer) -> None:
    """Add ``lissajous``, ``bench`` and ``faults`` to ``app``."""
    app.command()(lissajous)
    app.command()(bench)
    app.command()(faults)
