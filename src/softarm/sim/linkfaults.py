"""Seeded faults of the link, injected by the simulated board (simulation only).

``loss`` drops datagrams in both directions; ``spike_probability`` holds an outgoing datagram
back by ``spike_s``; ``reorder`` holds one back by ``reorder_s`` so that later ones overtake it;
``duplicate`` sends one twice. ``stall_at_s``/``stall_s`` freeze the whole board (no ticks, no
packets in or out) once its clock reaches ``stall_at_s``; ``crash_at_s`` ends the server process
(board time, seconds since the last reset). ``mocap_silent_at_s`` stops the frame stream while
the board keeps answering. All draws come from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

_RANGES: dict[str, tuple[float, float]] = {
    "loss": (0.0, 0.99),
    "spike_probability": (0.0, 1.0),
    "spike_s": (0.0, 2.0),
    "reorder": (0.0, 1.0),
    "reorder_s": (0.0, 0.5),
    "duplicate": (0.0, 1.0),
    "stall_at_s": (0.0, math.inf),
    "stall_s": (0.0, 60.0),
    "crash_at_s": (0.0, math.inf),
    "mocap_silent_at_s": (0.0, math.inf),
    "seed": (0, 2**32 - 1),
}


@dataclass(frozen=True)
class LinkFaults:
    """Link faults of the simulated board (see the module docstring; probabilities per
    datagram, times in seconds)."""

    loss: float = 0.0
    spike_probability: float = 0.0
    spike_s: float = 0.05
    reorder: float = 0.0
    reorder_s: float = 0.012
    duplicate: float = 0.0
    stall_at_s: float = math.inf
    stall_s: float = 0.0
    crash_at_s: float = math.inf
    mocap_silent_at_s: float = math.inf
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = _RANGES[f.name]
            v = getattr(self, f.name)
            if not (lo <= v <= hi) or (math.isnan(v)):
                raise ValueError(f"--link-fault {f.name}={v} must be in [{lo:g}, {hi:g}]")

    @classmethod
    def parse(cls, items: list[str]) -> LinkFaults:
        """From ``name=value`` strings (the ``--link-fault`` options).

        Raises
        ------
        ValueError
            Naming the item and the allowed names or range.
        """
        kw: dict[str, Any] = {}
        names = [f.name for f in fields(cls)]
        for item in items:
            name, sep, raw = item.partition("=")
            if not sep or name not in names:
                raise ValueError(f"--link-fault {item!r}: expected NAME=VALUE, NAME in {names}")
            try:
                kw[name] = int(raw) if name == "seed" else float(raw)
            except ValueError:
                raise ValueError(f"--link-fault {item!r}: {raw!r} is not a number") from None
        return cls(**kw)

    @property
    def active(self) -> bool:
        """Whether any fault is configured."""
        return self != LinkFaults(seed=self.seed)


class Shaper:
    """Applies :class:`LinkFaults` to datagrams: :meth:`lost` on receipt, :meth:`push` then
    :meth:`due` on sending (a queue ordered by release time [s, ``time.perf_counter``])."""

    def __init__(self, faults: LinkFaults) -> None:
        self.f = faults
        self.rng = np.random.default_rng(faults.seed)
        self._queue: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.injected: dict[str, int] = {}

    def _hit(self, p: float, kind: str) -> bool:
        if p > 0.0 and self.rng.random() < p:
            self.injected[kind] = self.injected.get(kind, 0) + 1
            return True
        return False

    def lost(self) -> bool:
        """Whether a received datagram is lost (counted under ``loss_in``)."""
        return self._hit(self.f.loss, "loss_in")

    def push(self, data: bytes, now: float) -> None:
        """Queue an outgoing datagram (lost, delayed, held back or doubled as configured)."""
        if self._hit(self.f.loss, "loss_out"):
            return
        delay = 0.0
        if self._hit(self.f.spike_probability, "spike"):
            delay = self.f.spike_s
        elif self._hit(self.f.reorder, "reorder"):
            delay = self.f.reorder_s
        copies = 2 if self._hit(self.f.duplicate, "duplicate") else 1
        for _ in range(copies):
            self._n += 1
            heapq.heappush(self._queue, (now + delay, self._n, data))

    def due(self, now: float) -> list[bytes]:
        """The datagrams whose release time has come, in release order."""
        out = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        return out

    def next_release(self) -> float:
        """Release time of the next queued datagram (inf when none)."""
        return self._queue[0][0] if self._queue else math.inf
