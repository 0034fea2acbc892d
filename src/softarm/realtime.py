"""Wall-clock pacing of the 50 Hz loop (the real-time mode of :func:`softarm.runner.run`).

Step n is *released* at ``t0 + n·dt`` (``time.perf_counter``, an absolute grid: lateness never
accumulates). Per step the pacer records

* ``wake_late_s``: how late the loop started the step after its release (jitter);
* ``loop_latency_s``: release → command sent (wake-up lateness plus the stack's computation);
* ``e2e_latency_s``: command sent → the board's first state acknowledging it (NaN when the
  backend does not report it or the acknowledgement did not come before the next release);
* ``deadline_miss``: the command left after the next release (the step overran its period).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def sleep_until(deadline: float) -> None:
    """Sleep until ``time.perf_counter() >= deadline`` (no busy wait)."""
    while True:
        left = deadline - time.perf_counter()
        if left <= 0:
            return
        time.sleep(left)


@contextmanager
def fifo_priority(priority: int) -> Iterator[str]:
    """Run the block with the process at ``SCHED_FIFO`` priority ``priority`` (1–99; 0: leave
    the scheduling alone), restoring the previous policy after it. Yields what was obtained:
    ``"SCHED_FIFO <p>"``, ``"default"``, or ``"default (SCHED_FIFO not permitted)"``. The loops
    sleep between steps, so they hold a core only while computing a step."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        yield "default"
        return
    old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        yield "default (SCHED_FIFO not permitted)"
        return
    try:
        yield f"SCHED_FIFO {priority}"
    finally:
        os.sched_setscheduler(0, old_policy, old_param)


@dataclass
class Pacer:
    """Releases the steps of one run on the wall clock and records their timing (seconds)."""

    period_s: float
    t0: float = 0.0
    wake_late_s: list[float] = field(default_factory=list)
    loop_latency_s: list[float] = field(default_factory=list)
    e2e_latency_s: list[float] = field(default_factory=list)
    scheduling: str = "default"

    def start(self, t0: float | None = None) -> None:
        """Step 0 is released at ``t0`` [s, perf_counter] (default: now)."""
        self.t0 = time.perf_counter() if t0 is None else float(t0)

    def release(self, n: int) -> float:
        """Release time of step ``n`` [s, perf_counter]."""
        return self.t0 + n * self.period_s

    def woke(self, n: int) -> None:
        """The loop starts step ``n`` now."""
        self.wake_late_s.append(time.perf_counter() - self.release(n))

    def sent(self, n: int) -> None:
        """The command of step ``n`` left now."""
        self.loop_latency_s.append(time.perf_counter() - self.release(n))

    def acknowledged(self, latency_s: float) -> None:
        """End-to-end latency of the step's command (NaN: not acknowledged in time)."""
        self.e2e_latency_s.append(latency_s)

    def arrays(self) -> dict[str, np.ndarray]:
        """Per-step records (``rt_*`` columns of the run log)."""
        n = len(self.loop_latency_s)
        e2e = (self.e2e_latency_s + [math.nan] * n)[:n]
        return {
            "rt_wake_late_s": np.asarray(self.wake_late_s[:n], dtype=float),
            "rt_loop_latency_s": np.asarray(self.loop_latency_s, dtype=float),
            "rt_e2e_latency_s": np.asarray(e2e, dtype=float),
            "rt_deadline_miss": (np.asarray(self.loop_latency_s) > self.period_s).astype(float),
        }


def summarize(
    columns: dict[str, np.ndarray], period_s: float, scheduling: str = "default"
) -> dict[str, Any]:
    """Headline timing figures of one or more runs' ``rt_*`` columns (milliseconds)."""

    def pct(x: np.ndarray, q: float) -> float | None:
        x = x[np.isfinite(x)]
        return round(float(np.percentile(x, q)) * 1e3, 4) if x.size else None

    loop, late = columns["rt_loop_latency_s"], columns["rt_wake_late_s"]
    e2e, miss = columns["rt_e2e_latency_s"], columns["rt_deadline_miss"]
    n = int(loop.size)
    return {
        "steps": n,
        "period_ms": period_s * 1e3,
        "scheduling": scheduling,
        "deadline_misses": int(miss.sum()),
        "deadline_miss_fraction": float(miss.sum() / n) if n else 0.0,
        "loop_latency_ms": {"median": pct(loop, 50), "p99": pct(loop, 99), "max": pct(loop, 100)},
        "jitter_ms": {
            "median": pct(late, 50),
            "p99": pct(late, 99),
            "std": round(float(np.std(late)) * 1e3, 4) if late.size else None,
        },
        "e2e_latency_ms": {
            "median": pct(e2e, 50),
            "p99": pct(e2e, 99),
            "unacknowledged": int(np.sum(~np.isfinite(e2e))),
        },
    }
