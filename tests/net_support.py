"""Shared pieces of the link tests: a virtual board on a free loopback port in a thread, a
hold policy, and a supervised real-time run over the link."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from softarm.backends.base import Command, Measurement
from softarm.backends.net import NetCell
from softarm.runner import RunLog, run
from softarm.sim.linkfaults import LinkFaults
from softarm.sim.served import Served, free_socket
from softarm.sim.served import served_board as sim_served_board
from softarm.simconfig import SimConfig, load_config
from softarm.supervisor import Supervisor, SupervisorConfig

__all__ = [
    "HOLD_BAR", "RT_PRIORITY", "Hold", "free_socket", "served_board", "stop_time", "supervised_run",
]  # fmt: skip

HOLD_BAR = np.array([1.2, 1.0, 1.1])
# Both loops at SCHED_FIFO 10 where permitted (they sleep between steps), so that the behaviour
# tested is the link's and not the host's load; without the permission they run as usual.
RT_PRIORITY = "net.rt_priority=10"


@contextmanager
def served_board(
    faults: LinkFaults | None = None, overrides: list[str] | None = None, seed: int = 0
) -> Iterator[Served]:
    """Serve a :class:`VirtualBoard` on a free port until the block ends
    (:func:`softarm.sim.served.served_board` on the default config with ``overrides``)."""
    cfg = load_config(overrides=[RT_PRIORITY, *(overrides or [])])
    with sim_served_board(cfg, seed, faults) as s:
        yield s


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
