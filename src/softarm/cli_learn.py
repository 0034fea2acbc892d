"""``softarm learn``: serial norm-optimal ILC on the twin (paper Sec. V-B, VI-A; thin caller).

Runs :func:`softarm.pipeline.learn_phase`. Run directory: ``config.yaml``, ``provenance.json``,
``model.json`` (when identified here), ``certificate.json``, ``learning/`` (driver state,
manifest), ``trials/iter_NNNNN.json``, ``metrics.json``, ``figures/{iterations,convergence}.png``.
``--resume`` continues a killed run; a larger ``--iterations`` extends a finished one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from softarm.cli_common import RunOptions, experiment, finish_run
from softarm.model.params import AXES

TaskOpt = Annotated[str, typer.Option("--task", help="carry, return or pick.")]
ItersOpt = Annotated[
    int | None,
    typer.Option("--iterations", min=1, max=500, help="Learning updates (default: config)."),
]
ModelOpt = Annotated[
    Path | None, typer.Option("--model", help="Identified model (JSON); default: identify first.")
]
ValveOpt = Annotated[
    Path | None,
    typer.Option(
        "--valve-rates",
        help="valve_rates.json (or a run's valves/ directory) for learning.constraints; "
        "default: measured on the arm first (RUN/valves).",
    ),
]
OverrideOpt = Annotated[
    bool, typer.Option("--override-certificate", help="Learn even if not certified.")
]


@experiment("runs/learn", resume=True)
def learn(
    run: RunOptions,
    task: TaskOpt = "carry",
    iterations: ItersOpt = None,
    model: ModelOpt = None,
    override_certificate: OverrideOpt = False,
    valve_rates: ValveOpt = None,
) -> None:
    """Norm-optimal serial ILC (carry with load, return, pick = axial approach)."""
    from softarm import pipeline
    from softarm.progress import bar

    given = run.given_model(model)
    sim, run_dir = run.setup()
    cfg, cell = sim.stack(), run.cell(sim)
    lpv = run.model_for(given, cfg, cell, run_dir)
    from softarm.pipeline.valves import rates_for

    rates = rates_for(cfg, cell, lpv, run_dir, valve_rates)
    n = (cfg.learning.iterations if iterations is None else iterations) + 1
    with bar("learning", n) as b:
        res = pipeline.learn_phase(
            cfg, cell, lpv, task, run_dir, iterations, run.resume, override_certificate, b,
            valve_rates=rates,
        )  # fmt: skip
    pipeline.save_result(res, run_dir)
    finish_run(run_dir)
    typer.echo(f"learn: wrote {run_dir}")
    m = res.metrics
    for a in AXES:
        r, x = m["rms_error_deg"][a], m["max_error_deg"][a]
        typer.echo(
            f"  {a}: RMS {r[0]:.3g}° → {r[-1]:.3g}°, max {x[0]:.3g}° → {x[-1]:.3g}°, "
            f"floor {m['non_repetitive_floor_deg'][a]:.3g}°"
        )


def register(app: typer.Typer) -> None:
    """Add the ``learn`` command to ``app``."""
    app.command("learn")(learn)
