"""``softarm campaign SPEC.yaml --out DIR``: a robustness campaign on ``dask.distributed``.

A thin caller of :func:`softarm.campaign.run_campaign` (the spec, the cells, resumption and the
files are described in :mod:`softarm.campaign`). A local cluster of ``--workers`` processes by
default, ``--scheduler ADDRESS`` for a running dask scheduler (its workers need softarm
installed and ``DIR`` on a shared file system). ``--resume`` continues a campaign, skipping its
finished cells; ``--force`` replaces it (every cell rerun).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from softarm.cli_common import (
    AllowChangedConfigOpt,
    ForceOpt,
    RunFailedError,
    UserError,
    guarded,
)

SpecArg = Annotated[Path, typer.Argument(help="Campaign file (YAML), e.g. campaigns/robust.yaml.")]
CampaignOutOpt = Annotated[
    Path | None, typer.Option("--out", help="Campaign directory (default: runs/campaign-NAME).")
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option("--scheduler", help="Address of a dask scheduler (default: a local cluster)."),
]
WorkersOpt = Annotated[
    int, typer.Option("--workers", min=1, max=512, help="Worker processes of the local cluster.")
]
ResumeOpt = Annotated[
    bool, typer.Option("--resume", help="Continue the campaign in --out (finished cells skipped).")
]


def campaign(
    spec: SpecArg,
    out: CampaignOutOpt = None,
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = 2,
    resume: ResumeOpt = False,
    force: ForceOpt = False,
    allow_changed_config: AllowChangedConfigOpt = False,
) -> None:
    """Run a campaign: pipeline runs or trials from a learnt state over arm variants, objects
    and seeds, as cells on a dask cluster; one results table and each cell's run directory."""

    def go() -> None:
        try:
            from softarm.campaign import SpecError, expand, read_spec, run_campaign
        except ImportError as exc:
            raise UserError(
                f"campaign: {exc.name} is not installed; pip install 'softarm[campaign]'"
            ) from None
        from softarm.progress import bar

        try:
            parsed = read_spec(spec)
            n_cells = len(expand(parsed, spec.resolve().parent))
        except SpecError as exc:
            raise UserError(str(exc)) from None
        target = out if out is not None else Path("runs") / f"campaign-{parsed.name}"
        with bar("campaign cells", n_cells) as b:
            try:
                res = run_campaign(
                    spec, target, scheduler=scheduler, workers=workers, force=force,
                    resume=resume, allow_changed_config=allow_changed_config, progress=b,
                    echo=typer.echo,
                )  # fmt: skip
            except SpecError as exc:
                raise UserError(str(exc)) from None
        typer.echo(f"campaign: wrote {target}")
        typer.echo(
            f"  {len(res.rows)} cells finished ({len(res.ran)} run now, {len(res.skipped)} "
            f"skipped as finished); results.parquet, results.csv, figures/"
        )
        for cid, msg in res.errors.items():
            typer.echo(f"  not finished: {cid}: {msg}", err=True)
        if res.errors:
            raise RunFailedError(f"{len(res.errors)} cell(s) not finished; --resume retries them")

    guarded(go)


def register(app: typer.Typer) -> None:
    """Add the ``campaign`` command to ``app``."""
    app.command("campaign")(campaign)
