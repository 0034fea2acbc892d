"""Per arm-tick cost of the twin against its arithmetic bound (CPU time, robust to a shared
machine).

    PYTHONPATH=src python benchmarks/twin_profile.py [--arms 16] [--seconds 4]

Prints, and writes as JSON with ``--out FILE``:

* ``batch_ns_per_arm_tick``: the batch kernel (:meth:`SimBatch.run_schedule`, one thread),
  process CPU time per arm and 1 kHz tick (the bench's setpoint schedule);
* ``single_ns_per_tick``: one arm through :meth:`SimBackend.step` (the 50 Hz loop: 20 ticks of
  kernel per call plus the Python boundary), and ``single_kernel_ns_per_tick`` for the same
  ticks through :func:`softarm.twin.core.advance` alone, so the boundary's share is their
  difference;
* ``bound_ns_per_arm_tick``: the arithmetic bound, a compiled loop doing per tick exactly the
  operations that cannot be removed without changing the twin's results, counted from the
  default twin's code path (:data:`CENSUS`): the libm calls (noise by Box–Muller, the angles'
  sine and cosine in each RK4 stage, supply ripple, motion capture), the divisions and square
  roots. Additions and multiplications are left out, so the bound is optimistic.

CPU time (``time.process_time``) rather than wall time: on a loaded machine a descheduled
process does not count; the numbers are the minimum over repeats.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

# Per tick of the default twin (no object on the tray, frames every 5 ticks):
# pressure sensors 3 normals (log, sqrt, cos each) + 6 divisions; PID 3 x 2 divisions; torque
# noise 2 normals; ripple 1 sin; 4 RK4 stages x (sin, cos of beta; about 30 divisions and 6
# square roots: joint, Prony, angular and axial accelerations, 3 x valve flow and chamber rate);
# a motion-capture frame every 5 ticks (3 normals, 1 uniform, sin/cos x 2, asin, atan2).
CENSUS = {
    "log": 5 + 3 / 5,
    "cos": 5 + 4 + (3 + 2) / 5,
    "sin": 1 + 4 + 2 / 5,
    "asin_atan2": 2 / 5,
    "sqrt": 5 + 4 * 6 + (3 + 1) / 5,
    "div": 6 + 6 + 4 * 30,
}


@nb.njit(cache=True)
def _bound_kernel(n: int, c_log: int, c_cos: int, c_sin: int, c_sqrt: int, c_div: int) -> float:
    """``n`` ticks of the census' operations: independent of each other (throughput, not
    latency), on values the compiler cannot precompute."""
    acc = 0.0
    for k in range(n):
        v = 0.25 + 0.5 * ((k * 0.618033988749895) % 1.0)
        for j in range(c_log):
            acc += math.log(v + j * 1e-3)
        for j in range(c_cos):
            acc += math.cos(v + j * 1e-3)
        for j in range(c_sin):
            acc += math.sin(v + j * 1e-3)
        for j in range(c_sqrt):
            acc += math.sqrt(v + j * 1e-3)
        for j in range(c_div):
            acc += 1.0 / (v + j * 1e-3)
    return acc


def bound_ns(ticks: int = 200_000, repeats: int = 5) -> float:
    """CPU time per tick of the census [ns] (asin/atan2 counted as two cosines)."""
    c = CENSUS
    args = (
        round(c["log"]),
        round(c["cos"] + 2 * c["asin_atan2"]),
        round(c["sin"]),
        round(c["sqrt"]),
        round(c["div"]),
    )
    _bound_kernel(10, *args)
    best = math.inf
    for _ in range(repeats):
        t0 = time.process_time()
        _bound_kernel(ticks, *args)
        best = min(best, time.process_time() - t0)
    return best / ticks * 1e9


def batch_ns(cfg: Any, arms: int, seconds: float, repeats: int = 5) -> float:
    """CPU time per arm-tick of :meth:`SimBatch.run_schedule` on one thread [ns]."""
    from softarm.bench import _setpoint_schedule
    from softarm.sim.backend import SimBatch

    nb.set_num_threads(1)
    sim = SimBatch(cfg, arms, seed=0)
    n = round(seconds * cfg.timing.outer_rate_hz)
    sched = _setpoint_schedule(cfg, n, 0)
    sp = np.repeat(sched[:, None, :], arms, axis=1)
    sim.reset(sched[0], settle_s=0.1)
    sim.run_schedule(sp[:2])
    best = math.inf
    for _ in range(repeats):
        sim.reset(sched[0], settle_s=0.1)
        t0 = time.process_time()
        sim.run_schedule(sp)
        best = min(best, time.process_time() - t0)
    return best / (arms * n * cfg.timing.inner_rate_hz // cfg.timing.outer_rate_hz) * 1e9


def single_ns(cfg: Any, seconds: float, repeats: int = 5) -> tuple[float, float]:
    """CPU time per tick [ns] of one arm: through ``SimBackend.step``, and of the kernel alone."""
    from softarm.backends.base import Command
    from softarm.bench import _setpoint_schedule
    from softarm.sim.backend import SimBackend

    b = SimBackend(cfg, seed=0)
    n = round(seconds * cfg.timing.outer_rate_hz)
    sched = _setpoint_schedule(cfg, n, 0)
    cmds = [Command(s) for s in sched]
    b.reset(sched[0], settle_s=0.1)
    b.step(cmds[0])
    ratio = b.clock.ratio
    full = kern = math.inf
    for _ in range(repeats):
        b.reset(sched[0], settle_s=0.1)
        t0 = time.process_time()
        for c in cmds:
            b.step(c)
        full = min(full, time.process_time() - t0)
        b.reset(sched[0], settle_s=0.1)
        t0 = time.process_time()
        for k in range(n):
            b._advance(sched[k], cmds[k].vacuum, ratio, k * ratio, None)
        kern = min(kern, time.process_time() - t0)
    return full / (n * ratio) * 1e9, kern / (n * ratio) * 1e9


def main() -> None:
    from softarm.simconfig import load_config

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arms", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    cfg = load_config()
    full, kern = single_ns(cfg, a.seconds)
    res = {
        "batch_ns_per_arm_tick": batch_ns(cfg, a.arms, a.seconds),
        "single_ns_per_tick": full,
        "single_kernel_ns_per_tick": kern,
        "bound_ns_per_arm_tick": bound_ns(),
        "census_per_tick": CENSUS,
    }
    res["batch_over_bound"] = res["batch_ns_per_arm_tick"] / res["bound_ns_per_arm_tick"]
    for k, v in res.items():
        print(f"{k}: {v if isinstance(v, dict) else round(v, 2)}")
    if a.out is not None:
        a.out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
