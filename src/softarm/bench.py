"""Speed benchmark of the twin (stored as JSON by ``softarm bench``; never a timed test).

* ``single_trial_real_time_factor``: one arm, the full twin, closed 1 kHz pressure loops under
  50 Hz setpoint steps (a new random Delta-Representation setpoint every 0.5 s), through the
  backend interface as the stack uses it. Simulated time / wall time, median over repeats,
  after a warm-up that compiles the kernels.
* ``batch_real_time_factor``: ``batch_size`` independent arms stepped together
  (:class:`~softarm.sim.backend.SimBatch`, parallel over the cores): arms × simulated time /
  wall time, median over repeats.
* ``peer_real_time_factor``: the public MuJoCo twin of another pneumatic arm (PyPI
  ``soft-robotic-arm``, its own 100 Hz interface), timed in the same run when it is installed
  (``pip install -e '.[bench]'``); ``peer_status`` says why it was not measured otherwise.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from typing import Any

import numpy as np

from softarm.allocation import BellowsGeometry, xi
from softarm.backends.base import Command
from softarm.sim.backend import SimBackend, SimBatch
from softarm.simconfig import SimConfig


def _setpoint_schedule(cfg: SimConfig, n_steps: int, seed: int) -> np.ndarray:
    """Setpoints (n_steps, 3) [bar]: a random (p̄, Δp_α, Δp_β) [bar] held for 0.5 s each,
    through ξ of the stated placement ``arm.bellows_angles_deg``."""
    rng = np.random.default_rng(seed)
    geo = BellowsGeometry(cfg.arm.bellows_angles_deg)
    hold = max(1, round(0.5 * cfg.timing.outer_rate_hz))
    lo, hi = cfg.arm.pbar_range_bar
    out = np.empty((n_steps, 3))
    for start in range(0, n_steps, hold):
        pbar = rng.uniform(lo, hi)
        dpa, dpb = rng.uniform(-0.6, 0.6, size=2)
        out[start : start + hold] = np.array(xi(pbar, dpa, dpb, geo)).reshape(3)
    return out


def time_single(cfg: SimConfig, seed: int, duration_s: float) -> float:
    """Real-time factor of one closed-loop trial of ``duration_s`` simulated seconds."""
    backend = SimBackend(cfg, seed=seed)
    n = round(duration_s * cfg.timing.outer_rate_hz)
    sched = _setpoint_schedule(cfg, n, seed)
    backend.reset(sched[0], settle_s=0.5)
    t0 = time.perf_counter()
    for k in range(n):
        backend.step(Command(sched[k]))
    return n / cfg.timing.outer_rate_hz / (time.perf_counter() - t0)


def time_batch(cfg: SimConfig, seed: int, duration_s: float, batch: int) -> float:
    """Aggregate real-time factor of ``batch`` arms for ``duration_s`` simulated seconds.

    The batch runs the same kind of setpoint schedule as the single trial, each arm its own
    disturbances and noise, in one compiled call parallel over the arms
    (:meth:`SimBatch.run_schedule`).
    """
    sim = SimBatch(cfg, batch, seed=seed)
    n = round(duration_s * cfg.timing.outer_rate_hz)
    sched = _setpoint_schedule(cfg, n, seed)
    sim.reset(sched[0], settle_s=0.5)
    sp = np.repeat(sched[:, None, :], batch, axis=1)
    t0 = time.perf_counter()
    sim.run_schedule(sp)
    return batch * n / cfg.timing.outer_rate_hz / (time.perf_counter() - t0)


def time_peer(duration_s: float) -> tuple[float | None, str]:
    """Real-time factor of the ``soft-robotic-arm`` MuJoCo twin at its 100 Hz interface."""
    try:
        from soft_robotic_arm import make_sim  # type: ignore[import-not-found]
    except Exception as exc:
        return None, f"not measured: soft-robotic-arm not importable ({type(exc).__name__})"
    sim = make_sim(control_hz=100.0)
    sim.reset()
    rng = np.random.default_rng(0)
    n = round(duration_s * 100)
    cmds = [np.full(4, rng.uniform(2.0, 7.0)) for _ in range(n // 50 + 1)]
    for _ in range(20):  # warm-up
        sim.step(cmds[0])
    t0 = time.perf_counter()
    for k in range(n):
        sim.step(cmds[k // 50])
    return n / 100.0 / (time.perf_counter() - t0), "measured"


def run_benchmarks(
    cfg: SimConfig,
    seed: int,
    duration_s: float,
    batch_size: int,
    repeats: int,
    peer: bool = True,
) -> dict[str, Any]:
    """Run all benchmarks side by side in one process and return the figures."""
    time_single(cfg, seed, 1.0)  # compile and warm up
    time_batch(cfg, seed, 1.0, min(batch_size, 2))
    singles, batches, peers = [], [], []
    status = "not requested"
    for r in range(repeats):
        singles.append(time_single(cfg, seed + r, duration_s))
        batches.append(time_batch(cfg, seed + r, duration_s / 4, batch_size))
        if peer:
            rtf, status = time_peer(min(duration_s, 10.0))
            if rtf is not None:
                peers.append(rtf)
    out: dict[str, Any] = {
        "single_trial_real_time_factor": statistics.median(singles),
        "batch_real_time_factor": statistics.median(batches),
        "batch_size": batch_size,
        "repeats": repeats,
        "single_trial_duration_s": duration_s,
        "batch_duration_s": duration_s / 4,
        "single_trial_samples": singles,
        "batch_samples": batches,
        "peer_status": status,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            # other processes' load during the run (1-minute average): the ratios to the peer
            # are measured side by side, the absolute factors shrink on a shared machine
            "load_average_1min": os.getloadavg()[0],
        },
        "targets": {"single_trial_real_time_factor": 100.0, "batch_real_time_factor": 1000.0},
    }
    if peers:
        out["peer_real_time_factor"] = statistics.median(peers)
        out["peer_samples"] = peers
        out["single_over_peer_ratio"] = (
            out["single_trial_real_time_factor"] / out["peer_real_time_factor"]
        )
        out["batch_over_peer_ratio"] = out["batch_real_time_factor"] / out["peer_real_time_factor"]
    return out
