"""Shared pieces of the link tests: a virtual board on a free loopback port in a thread, a
hold policy, and a supervised real-time run over the link."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from softarm.backends.base import Command, Measurement
from softarm.backends.net import NetCell
from softarm.runner import RunLog, run
from softarm.sim.board import BoardCrash, VirtualBoard
from softarm.sim.linkfaults import LinkFaults
from softarm.simconfig import SimConfig, load_config
from softarm.supervisor import Supervisor, SupervisorConfig

HOLD_BAR = np.array([1.2, 1.0, 1.1])
# Both loops at SCHED_FIFO 10 where permitted (they sleep between steps), so that the behaviour
# tested is the link's and not the host's load; without the permission they run as usual.
RT_PRIORITY = "net.rt_priority=10"


def free_socket() -> socket.socket:
    """A UDP socket bound to a free loopback port."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


@dataclass
class Served:
    """A board serving in a thread, its config (``net.port`` set) and a stop switch."""

    board: VirtualBoard
    cfg: SimConfig
    crashed: threading.Event


@contextmanager
def served_board(
    faults: LinkFaults | None = None, overrides: list[str] | None = None, seed: int = 0
) -> Iterator[Served]:
    """Serve a :class:`VirtualBoard` on a free port until the block ends."""
    sock = free_socket()
    port = sock.getsockname()[1]
    cfg = load_config(overrides=[f"net.port={port}", RT_PRIORITY, *(overrides or [])])
    board = VirtualBoard(cfg, seed, faults, sock=sock)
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


class Hold:
    """Policy holding constant setpoints [bar]."""

    def __init__(self, sp: np.ndarray = HOLD_BAR) -> None:
        self.sp = sp

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, Any]]:
        return Command(self.sp.copy()), {}


def supervised_run(cfg: SimConfig, steps: int, settle_s: float = 0.2) -> tuple[RunLog, Any]:
    """A real-time hold run over the link with the default supervisor; (log, backend)."""
    cell = NetCell.from_config(cfg)
    backend = cell.backend()
    sup = Supervisor(SupervisorConfig(max_pressure_bar=cfg.safety.max_pressure_bar))
    try:
        log = run(backend, Hold(), steps, HOLD_BAR, settle_s, supervisor=sup)
    finally:
        backend.close()
    return log, backend


def stop_time(log: RunLog) -> float | None:
    """Stack time [s] of the first protective stop, or None."""
    for e in log.events:
        if e["kind"] == "protective_stop":
            return float(e["time_s"])
    return None
