"""``softarm sim-server``: the twin as a virtual valve board and motion-capture stream on UDP,
in real time (protocol: docs/protocol.md; a thin caller of :mod:`softarm.sim.board`).

It binds to ``net.host:net.port`` (loopback by default), prints one ``listening`` line once
the twin is compiled and ready, serves until ``--duration`` passed, Ctrl-C or SIGTERM, and then
prints a JSON summary (counts, heartbeat vents, peak pressure, and under ``scores`` the twin's
verdict on each trial with the object: the experiment's score, which the stack never
receives). ``--link-fault NAME=VALUE`` injects seeded link faults
(:class:`softarm.sim.linkfaults.LinkFaults`); the ``crash_at_s`` fault ends the process at
once with exit code 70. With ``--serial`` the board serves on a new pseudo-terminal instead
(serial framing, docs/protocol.md) and prints its path; the stack then runs with
``--backend serial --backend-option port=PATH``.
"""

from __future__ import annotations

import json
import math
import os
import sys
from typing import Annotated

import typer

from softarm.cli_common import ConfigOpt, SeedOpt, SetOpt, UserError, guarded

CRASH_EXIT = 70


def sim_server(
    seed: SeedOpt = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    link_fault: Annotated[
        list[str] | None,
        typer.Option("--link-fault", help="Link fault NAME=VALUE, e.g. loss=0.2 (repeatable)."),
    ] = None,
    duration: Annotated[
        float,
        typer.Option("--duration", min=0.0, help="Serve this many seconds (default: forever)."),
    ] = math.inf,
    serial: Annotated[
        bool, typer.Option("--serial", help="Serve on a new pseudo-terminal instead of UDP.")
    ] = False,
) -> None:
    """Serve the twin as a networked valve board and motion capture, in real time."""

    def go() -> None:
        from softarm.sim.board import BoardCrash, VirtualBoard
        from softarm.sim.linkfaults import LinkFaults
        from softarm.simconfig import load_config

        cfg = load_config(config, set_ or [])
        try:
            faults = LinkFaults.parse(link_fault or [])
        except ValueError as exc:
            raise UserError(str(exc)) from None
        if serial:
            from softarm.sim.serial_board import serial_board

            board, port = serial_board(cfg, seed, faults)
            where = port.slave_path
        else:
            try:
                board = VirtualBoard(cfg, seed, faults)
            except OSError as exc:
                raise UserError(f"net.host/net.port {cfg.net.host}:{cfg.net.port}: {exc}") from None
            where = f"{cfg.net.host}:{cfg.net.port}"
        typer.echo(f"sim-server: listening on {where} (seed {seed})")
        sys.stdout.flush()
        try:
            board.serve(duration)
        except BoardCrash as exc:
            typer.echo(f"sim-server: {exc}", err=True)
            os._exit(CRASH_EXIT)
        except KeyboardInterrupt:
            pass
        finally:
            typer.echo(json.dumps(board.summary()))
            sys.stdout.flush()

    guarded(go)


def register(app: typer.Typer) -> None:
    """Add the ``sim-server`` command to ``app``."""
    app.command("sim-server")(sim_server)
