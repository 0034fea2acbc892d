"""Tracking over the link in real time against the in-process run (issue #15 acceptance).

``softarm sim-server`` runs in its own process on loopback; this process tracks the ``carry``
trajectory with and without the load through :class:`softarm.backends.net.NetCell`, repeated
until at least ``--seconds`` of real-time loop have run, once per ``--priorities`` entry
(0: default scheduling; p > 0: both loops at ``SCHED_FIFO`` p, where permitted). The same
tracking runs in simulated time in-process for seeds 0–4 (the seed spread). Writes
``benchmarks/results/net_realtime.json`` with the deadline misses, loop/e2e latency
percentiles, the server's counts and the tracking errors side by side, and the machine's load
average.

Run: ``python benchmarks/net_realtime.py`` (about 5 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import sim_server
from softarm import pipeline
from softarm.backends.net import NetCell
from softarm.sim.cell import TwinCell
from softarm.simconfig import load_config

OUT = Path(__file__).parent / "results" / "net_realtime.json"
KEYS = ("rms_error_deg_no_load", "max_error_deg_no_load", "rms_error_deg_with_load")


def _errors(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: metrics[k] for k in (*KEYS, "max_error_deg_with_load") if k in metrics}


def _start_server(port: int, seed: int, priority: int) -> subprocess.Popen[str]:
    args = ["--seed", str(seed), "--set", f"net.port={port}"]
    args += ["--set", f"net.rt_priority={priority}"]
    return sim_server.start(*args)[0]


def _over_the_link(cfg: Any, model: Any, seconds: float, priority: int) -> dict[str, Any]:
    """Track seed 0 over the link until ``seconds`` of real-time loop ran."""
    load_before = os.getloadavg()[0]
    server = _start_server(cfg.net.port, 0, priority)
    cell = NetCell.from_config(cfg)
    runs: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def steps() -> int:
        return sum(len(c["rt_loop_latency_s"]) for b in cell.backends for c in b.realtime_columns)

    try:
        while steps() < seconds * cfg.timing.outer_rate_hz:
            res = pipeline.track(cfg.stack(), cell, model, closed_loop_sine=False)
            runs.append(_errors(res.metrics))
    finally:
        server.terminate()
        out, _ = server.communicate(timeout=30)
    return {
        "realtime": cell.realtime_report(),
        "wall_s": round(time.perf_counter() - t0, 1),
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "server": json.loads(out.strip().splitlines()[-1]),
        "tracking_seed0": runs,
    }


def _outside(spread: dict[str, list[float]], runs: list[dict[str, Any]]) -> dict[str, float]:
    """How far [deg] the link runs' α errors fall outside the in-process seed range (0: inside;
    NaN: a run stopped)."""
    return {
        k: max(max(spread[k][0] - r[k]["alpha"], r[k]["alpha"] - spread[k][1], 0.0) for r in runs)
        for k in spread
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--port", type=int, default=47870)
    ap.add_argument("--priorities", type=int, nargs="+", default=[0, 10])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    cfg = load_config(overrides=[f"net.port={args.port}"])
    stack = cfg.stack()
    model = pipeline.identify(stack, TwinCell(cfg, seed=0)).value
    local = {
        s: _errors(pipeline.track(stack, TwinCell(cfg, s), model, closed_loop_sine=False).metrics)
        for s in range(5)
    }
    spread = {
        k: [min(r[k]["alpha"] for r in local.values()), max(r[k]["alpha"] for r in local.values())]
        for k in KEYS
    }
    modes = {}
    for prio in args.priorities:
        c = load_config(overrides=[f"net.port={args.port}", f"net.rt_priority={prio}"])
        m = _over_the_link(c, model, args.seconds, prio)
        m["alpha_outside_in_process_spread_deg"] = _outside(spread, m["tracking_seed0"])
        modes[f"rt_priority={prio}"] = m
        print(json.dumps({"scheduling": m["realtime"]["scheduling"], **m["realtime"]}, indent=1))
    result = {
        "command": "python benchmarks/net_realtime.py",
        "cpus": os.cpu_count(),
        "modes": modes,
        "tracking_in_process_seeds0_4": local,
        "alpha_seed_spread_in_process_deg": spread,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
