"""``--backend serial``: the valve board on a serial line instead of UDP (control side).

The messages, their validation, the watchdog and the real-time behaviour are those of
:class:`softarm.backends.net.NetBackend`; only the transport differs: each backend is one
session (:class:`softarm.net.serial_link.SerialChannel`) on the cell's one serial line, framed
as in docs/protocol.md ("Serial link"). Options: ``port`` (e.g. ``/dev/ttyUSB0``), ``baud``,
``write_timeout_s`` and any field of the ``net`` section (time-outs, ``rt_priority``).

Line rate: the board sends a ``st`` frame (≈ 190 bytes) and an ``mc`` frame (≈ 110 bytes) per
capture period; at 200 Hz that is ≈ 60 kB/s, i.e. ≈ 0.6 Mbit/s with 8N1 (10 bits a byte), so
a UART needs ≥ 1 Mbaud (the default 2 Mbaud leaves a factor 3.4). A USB CDC-ACM board ignores
the rate.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from softarm.backends.base import Command
from softarm.backends.net import NetBackend, NetCell
from softarm.backends.options import split_options
from softarm.net.config import Net
from softarm.net.serial_link import SerialLink, open_serial
from softarm.timing import Clock


class SerialOptions(BaseModel):
    """Where the serial valve board is (``--backend-option port=… baud=…``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    port: str = Field(min_length=1, max_length=4096, description="serial device")
    baud: int = Field(2_000_000, ge=9600, le=20_000_000, description="line rate [bit/s]")
    write_timeout_s: float = Field(
        0.01, gt=0, le=1.0, description="a frame not written within this is dropped [s]"
    )


class SerialBackend(NetBackend):
    """A :class:`NetBackend` whose datagrams travel as frames of one serial session."""

    def __init__(
        self, link: SerialLink, net: Net, clock: Clock, load_kg: float = 0.0,
        with_object: bool = False,
    ) -> None:  # fmt: skip
        super().__init__(net, clock, load_kg, with_object)
        self.sock.close()  # the UDP socket of the base class: never used here
        self.link = link
        self.sock = link.channel()  # type: ignore[assignment]

    def close(self) -> None:
        """Send zero setpoints (vent) and end the session; the line stays open."""
        if self.sock.fileno() >= 0:
            for _ in range(3):
                self.send(Command(np.zeros(3)))
            self.sock.close()

    def link_summary(self) -> dict[str, Any]:
        """Datagram counts by outcome, with the line's framing drops (``frame_*``)."""
        return {**super().link_summary(), **self.link.counter.counts}


class SerialCell(NetCell):
    """Backends on one serial line (opened once, closed by :meth:`close`)."""

    kind = "serial"

    def __init__(self, link: SerialLink, net: Net, clock: Clock) -> None:
        super().__init__(net, clock)
        self.link = link

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> SerialBackend:
        """A new session on the line; the board builds the scene at the first reset."""
        b = SerialBackend(self.link, self.net, self.clock, load_kg, with_object)
        self.backends.append(b)
        return b

    def close(self) -> None:
        """End every session (vent), then close the line. Idempotent."""
        super().close()
        self.link.close()


def serial_cell(cfg: Any, seed: int = 0, **options: Any) -> SerialCell:
    """The ``--backend serial`` factory: ``port``, ``baud``, ``write_timeout_s`` and ``net``
    fields as options (``seed`` is the board's business).

    Raises
    ------
    ValueError
        A missing or unknown option, a value out of range, or a port that cannot be opened,
        naming it.
    """
    opts, net = split_options(SerialOptions, cfg, options, "serial")
    try:
        port = open_serial(opts.port, opts.baud, opts.write_timeout_s)
    except (OSError, RuntimeError) as exc:
        raise ValueError(f"serial option port={opts.port}: {exc}") from None
    clock = Clock(cfg.timing.inner_rate_hz, cfg.timing.outer_rate_hz)
    return SerialCell(SerialLink(port), net, clock)
