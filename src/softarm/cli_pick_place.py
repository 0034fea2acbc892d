"""``softarm pick-and-place``: the paper's application on the twin, end to end (Sec. VI-B).

A thin caller of :func:`softarm.pipeline.pick_and_place` (stages, resume and files are described
there). ``--warm-start-from RUN`` relearns a changed cycle from RUN's joint correction,
resampled phase by phase onto this cycle; ``--cycle-s X`` time-scales the cycle to a period of
X s (``pick_and_place.time_scale = X / cycle_s``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from softarm.cli_common import RunOptions, UserError, experiment, finish_run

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
    typer.Option("--cycle-s", min=0.5, max=60.0, help="Time-scale the cycle to this period \\[s]."),
]
FromOpt = Annotated[
    Path | None,
    typer.Option("--warm-start-from", help="Relearn from this run's joint correction, resampled."),
]
OverrideOpt = Annotated[
    bool, typer.Option("--override-certificate", help="Learn even if not certified.")
]


@experiment("runs/pick_and_place", resume=True)
def pick_and_place(
    run: RunOptions,
    trials: TrialsOpt = None,
    model: ModelOpt = None,
    iterations: ItersOpt = None,
    cycle_s: CycleOpt = None,
    warm_start_from: FromOpt = None,
    override_certificate: OverrideOpt = False,
) -> None:
    """The pick-and-place application (paper Sec. VI-B): identify, design, learn the phases, warm
    start, learn the whole cycle jointly with the object, then N consecutive physical trials."""
    from softarm import pipeline
    from softarm.progress import bar

    lpv = pipeline.load_model(model) if model is not None else None
    if warm_start_from is not None and not (warm_start_from / "joint").is_dir():
        raise UserError(f"--warm-start-from: {warm_start_from} holds no joint learning")
    sim, run_dir = run.setup(_scaled_overrides(run.config, run.set_, cycle_s))
    cfg = sim.stack()
    initial = None
    if warm_start_from is not None:
        initial = pipeline.resampled_correction(warm_start_from, pipeline.build_cycle(cfg, lpv))
    m = pipeline.pick_and_place(
        cfg, run.cell(sim), run_dir, trials=trials, iterations=iterations, model=lpv,
        initial=initial, override_certificate=override_certificate, seed=run.seed,
        progress=bar, echo=typer.echo,
    )  # fmt: skip
    finish_run(run_dir, trials=m["trials"], successes=m["successes"])
    typer.echo(f"pick-and-place: wrote {run_dir}")
    typer.echo(
        f"  {m['successes']}/{m['trials']} successes after learning (failures "
        f"{m['failures']}), iteration 0: {m['iteration0_success_rate']}, (E) max error "
        f"{m['eject_max_error_deg']} deg, pipeline {m['pipeline_seconds']:.0f} s"
    )


def _scaled_overrides(config: Path | None, set_: list[str] | None, cycle_s: float | None) -> Any:
    """``set_`` plus ``pick_and_place.time_scale`` giving the period ``cycle_s`` (if given)."""
    from softarm.simconfig import load_config

    if cycle_s is None:
        return set_
    base = load_config(config, set_ or []).pick_and_place.cycle_s
    return [*(set_ or []), f"pick_and_place.time_scale={cycle_s / base!r}"]


def register(app: typer.Typer) -> None:
    """Add the ``pick-and-place`` command to ``app``."""
    app.command("pick-and-place")(pick_and_place)
