"""A virtual valve board serving in a thread of this process, on a free loopback port
(simulation side; the link tests, the link rows of the fault matrix and the short pick-and-place
over the link use it instead of a ``softarm sim-server`` process).

The board runs :meth:`softarm.sim.board.VirtualBoard.serve` in a daemon thread until the block
ends. A ``crash_at_s`` link fault ends that thread as it would end the server process: the
board's socket is closed and nothing answers any more (:attr:`Served.crashed` is set).
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from softarm.sim.board import BoardCrash, VirtualBoard
from softarm.sim.linkfaults import LinkFaults
from softarm.simconfig import SimConfig


def free_socket() -> socket.socket:
    """A UDP socket bound to a free loopback port."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


@dataclass
class Served:
    """A board serving in a thread, its config (``net.port`` set to the board's port) and
    whether it crashed (the ``crash_at_s`` fault)."""

    board: VirtualBoard
    cfg: SimConfig
    crashed: threading.Event


@contextmanager
def served_board(
    cfg: SimConfig, seed: int = 0, faults: LinkFaults | None = None
) -> Iterator[Served]:
    """Serve a :class:`VirtualBoard` of ``cfg`` (twin seed ``seed``, link ``faults``) on a free
    loopback port until the block ends; the yielded config points ``net`` at it."""
    sock = free_socket()
    port = sock.getsockname()[1]
    cfg = cfg.model_copy(update={"net": cfg.net.model_copy(update={"port": port})})
    try:
        board = VirtualBoard(cfg, seed, faults, sock=sock)
    except BaseException:
        sock.close()
        raise
    stop, crashed = threading.Event(), threading.Event()

    def serve() -> None:
        try:
            board.serve(stop=stop.is_set)
        except BoardCrash:
            crashed.set()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        yield Served(board, cfg, crashed)
    finally:
        stop.set()
        th.join(timeout=5)
        if sock.fileno() >= 0:
            sock.close()
