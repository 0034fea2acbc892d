"""``softarm track``: closed-loop tracking on the twin (paper Sec. V-A, Fig. 7; thin caller).

Runs :func:`softarm.pipeline.track` with the load mounted and the controller scheduled on it,
and without load; stability over the scheduled grid; the nominal closed-loop model against a
closed-loop stepped sine. Without ``--model`` a default identification runs first and its model
is saved in the run directory.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from softarm.cli_common import RunOptions, echo_metrics, experiment, finish_run

TrajOpt = Annotated[
    str, typer.Option("--trajectory", help="carry, return, or a waypoint file (.yaml/.toml/.json).")
]
MassOpt = Annotated[
    float | None,
    typer.Option("--mass", min=0.0, max=1.0, help="Load \\[kg] (default: arm.load_mass_kg)."),
]
ModelOpt = Annotated[
    Path | None, typer.Option("--model", help="Identified model (JSON); default: identify first.")
]


@experiment("runs/track")
def track(
    run: RunOptions,
    trajectory: TrajOpt = "carry",
    mass: MassOpt = None,
    model: ModelOpt = None,
    both: Annotated[
        bool, typer.Option("--both/--load-only", help="Also run without load (paper Fig. 7).")
    ] = True,
    closed_loop_sine: Annotated[
        bool, typer.Option(help="Closed-loop stepped sine against the nominal model.")
    ] = True,
) -> None:
    """Closed-loop α/β tracking with and without the load (paper Fig. 7), stability over the
    (p̄, m) grid and the nominal closed-loop model the learning uses."""
    from softarm import pipeline

    given = run.given_model(model)
    sim, run_dir = run.setup()
    cfg, cell = sim.stack(), run.cell(sim)
    lpv = run.model_for(given, cfg, cell, run_dir)
    res = pipeline.track(cfg, cell, lpv, trajectory, mass, both, closed_loop_sine, run.seed)
    pipeline.save_result(res, run_dir)
    finish_run(run_dir)
    typer.echo(f"track: wrote {run_dir}")
    keys = ["rms_error_deg_no_load", "max_error_deg_no_load", "rms_error_deg_with_load"]
    echo_metrics(res.metrics, [*keys, "max_error_deg_with_load"])
    echo_metrics(res.metrics, ["closed_loop_model_max_rel_error"])
    typer.echo(f"  stable over the grid: {res.metrics['stability']['all_stable']}")


def register(app: typer.Typer) -> None:
    """Add the ``track`` command to ``app``."""
    app.command("track")(track)
