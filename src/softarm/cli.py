"""Command-line interface: the application and its commands (each in its own ``cli_*`` module).

Every command is thin: parse, load the config, call :mod:`softarm.pipeline`, print. The command
modules import only :mod:`softarm.cli_common` and the library, never each other; this module
only assembles them. Exit codes: 0 success, 2 bad input (config, option value, data file,
existing run directory), 3 the run failed (unsafe command, backend fault), 130 interrupted.
"""

from __future__ import annotations

from typing import Annotated

import typer

from softarm import (
    __version__,
    cli_campaign,
    cli_experiments,
    cli_identify,
    cli_learn,
    cli_net,
    cli_pick_place,
    cli_report,
    cli_serial,
    cli_track,
)

app = typer.Typer(
    help="softarm: control stack of a spherical soft robotic arm (Delta Representation, LPV "
    "identification, gain-scheduled control, norm-optimal ILC, pick-and-place) with a simulated "
    "arm.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"softarm {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    """softarm: control stack of a spherical soft robotic arm with a simulated arm."""


for _module in (
    cli_experiments,
    cli_report,
    cli_identify,
    cli_track,
    cli_learn,
    cli_pick_place,
    cli_net,
    cli_serial,
    cli_campaign,
):
    _module.register(app)


def main() -> None:  # pragma: no cover - console entry
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
