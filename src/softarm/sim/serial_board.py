"""The virtual valve board (:class:`softarm.sim.board.VirtualBoard`) behind a serial line
instead of a UDP socket: the same board logic, heartbeat and link faults, framed as in
docs/protocol.md ("Serial link"), e.g. on a pseudo-terminal pair for tests and for
``softarm serial-board``.
"""

from __future__ import annotations

import errno
import os
import tty
from typing import Any

from softarm.net.serial_link import FdPort, SerialLink, SerialServerSocket
from softarm.sim.board import VirtualBoard
from softarm.sim.linkfaults import LinkFaults


class PtyPort(FdPort):
    """The master side of a pseudo-terminal pair, the slave kept open (so that reading never
    fails with EIO while no stack has the slave open) and set raw (no echo, no line editing;
    pyserial sets it raw again when the stack opens it)."""

    def __init__(self) -> None:
        master, self.slave_fd = os.openpty()
        tty.setraw(self.slave_fd)
        self.slave_path = os.ttyname(self.slave_fd)
        super().__init__(master)

    def read(self) -> bytes:
        """What has arrived (b"" if nothing, also while the slave side is closed)."""
        try:
            return super().read()
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b""
            raise

    def close(self) -> None:
        """Close both sides."""
        super().close()
        if self.slave_fd >= 0:
            os.close(self.slave_fd)
            self.slave_fd = -1


def serial_board(
    cfg: Any, seed: int = 0, faults: LinkFaults | None = None, port: Any = None
) -> tuple[VirtualBoard, Any]:
    """A :class:`VirtualBoard` serving on ``port`` (default: a new :class:`PtyPort`).

    Returns
    -------
    (VirtualBoard, port)
        The board (call ``serve``) and its port (``slave_path`` names the stack's end of a
        pseudo-terminal).
    """
    port = port if port is not None else PtyPort()
    sock = SerialServerSocket(SerialLink(port, any_session=True))
    return VirtualBoard(cfg, seed, faults, sock=sock), port
