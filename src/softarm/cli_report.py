"""``softarm report DIR``: the run's HTML report (paper-vs-measured table, Figs. 3–5 and 7–11).

Reads saved results only. Missing parts of the run are shown as "not in this run"; the command
fails (exit 2) only if DIR is not a directory.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from softarm.cli_common import UserError, guarded

DirArg = Annotated[Path, typer.Argument(help="Run directory (e.g. of softarm pick-and-place).")]
ReportOutOpt = Annotated[
    Path | None, typer.Option("--out", help="HTML file to write (default: DIR/report.html).")
]
LinkOpt = Annotated[
    bool,
    typer.Option("--link-images", help="Link the images relatively instead of embedding them."),
]


def report(run_dir: DirArg, out: ReportOutOpt = None, link_images: LinkOpt = False) -> None:
    """One HTML page of a run: the paper's headline figures beside the measured ones and every
    figure of the paper reproduced from the run (Fig. 11 drawn from the final cycle)."""

    def go() -> None:
        from softarm.report import build_report

        if not run_dir.is_dir():
            raise UserError(f"report: {run_dir} is not a run directory")
        res = build_report(run_dir, out, embed=not link_images)
        typer.echo(f"report: wrote {res.html}")
        for path in res.figures:
            typer.echo(f"  figure: {path}")
        if res.missing:
            typer.echo(f"  not in this run ({len(res.missing)}):")
            for item in res.missing:
                typer.echo(f"    {item}")

    guarded(go)


def register(app: typer.Typer) -> None:
    """Add the ``report`` command to ``app``."""
    app.command("report")(report)
