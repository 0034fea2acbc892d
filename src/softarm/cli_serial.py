"""``softarm serial-latency``: the self-test of the serial valve-board link (framing:
docs/protocol.md, "Serial link"; a thin caller of :mod:`softarm.net.serial_link`).

Echo round trips to the board at ``--port``, one at a time, reported as one JSON line (median,
99th percentile and maximum [ms], and how many were lost). ``softarm sim-server --serial``
serves the twin on a pseudo-terminal to try it without hardware.
"""

from __future__ import annotations

import json
from typing import Annotated

import typer

from softarm.cli_common import RunFailedError, UserError, guarded

PortOpt = Annotated[str, typer.Option("--port", help="Serial device, e.g. /dev/ttyUSB0.")]
BaudOpt = Annotated[
    int, typer.Option("--baud", min=9600, max=20_000_000, help="Line rate \\[bit/s].")
]


def serial_latency(
    port: PortOpt,
    baud: BaudOpt = 2_000_000,
    count: Annotated[int, typer.Option("--count", min=1, max=100_000)] = 500,
    size: Annotated[int, typer.Option("--size", min=12, max=512, help="Echo bytes.")] = 64,
    timeout: Annotated[
        float, typer.Option("--timeout", min=0.001, max=10.0, help="Lost after \\[s].")
    ] = 0.1,
) -> None:
    """Latency self-test of the serial line: echo round trips to the board, as JSON."""

    def go() -> None:
        from softarm.net.serial_link import SerialLink, echo_latency, open_serial

        try:
            link = SerialLink(open_serial(port, baud))
        except (OSError, RuntimeError) as exc:
            raise UserError(f"--port {port}: {exc}") from None
        try:
            res = echo_latency(link, count, size, timeout)
        finally:
            link.close()
        ms = {k.replace("_s", "_ms"): round(v * 1e3, 4) for k, v in res.items() if k.endswith("_s")}
        typer.echo(json.dumps({"count": res["count"], "lost": res["lost"],
                               "size_bytes": res["size_bytes"], **ms}))  # fmt: skip
        if res["lost"] == res["count"]:
            raise RunFailedError(f"--port {port}: no echo came back within {timeout} s")

    guarded(go)


def register(app: typer.Typer) -> None:
    """Add ``serial-latency`` to ``app``."""
    app.command("serial-latency")(serial_latency)
