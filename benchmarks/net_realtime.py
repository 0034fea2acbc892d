"""Tracking over the link in real time against the in-process run (issue #15 acceptance).

``softarm sim-server`` runs in its own process on loopback; this process tracks the ``carry``
trajectory with and without the load through :class:`softarm.backends.net.NetCell`, repeated
until at least ``--seconds`` of real-time loop have run. The same tracking runs in simulated
time in-process for seeds 0–4 (the seed spread). Writes ``benchmarks/results/net_realtime.json``
with the deadline misses, loop/e2e latency percentiles, the server's counts and the tracking
errors side by side, and the machine's load average.

Run: ``python benchmarks/net_realtime.py`` (about 2–3 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from softarm import pipeline
from softarm.backends.net import NetCell
from softarm.backends.twin_cell import TwinCell
from softarm.config import load_config

OUT = Path(__file__).parent / "results" / "net_realtime.json"
KEYS = ("rms_error_deg_no_load", "max_error_deg_no_load", "rms_error_deg_with_load")


def _errors(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: metrics[k] for k in (*KEYS, "max_error_deg_with_load") if k in metrics}


def _start_server(port: int, seed: int) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "softarm.cli", "sim-server", "--seed", str(seed)]
    proc = subprocess.Popen(
        [*cmd, "--set", f"net.port={port}"], stdout=subprocess.PIPE, text=True, env=os.environ
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if "listening" not in line:
        proc.kill()
        raise RuntimeError(f"sim-server did not start: {line!r}")
    return proc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--port", type=int, default=47870)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    cfg = load_config(overrides=[f"net.port={args.port}"])
    model = pipeline.identify(cfg, TwinCell(cfg, seed=0)).value
    local = {
        s: _errors(pipeline.track(cfg, TwinCell(cfg, s), model, closed_loop_sine=False).metrics)
        for s in range(5)
    }
    load_before = os.getloadavg()
    server = _start_server(args.port, seed=0)
    cell = NetCell.from_config(cfg)
    net_runs: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    try:
        while sum(
            len(c["rt_loop_latency_s"]) for b in cell.backends for c in b.realtime_columns
        ) < (args.seconds * cfg.timing.outer_rate_hz):
            res = pipeline.track(cfg, cell, model, closed_loop_sine=False)
            net_runs.append(_errors(res.metrics))
    finally:
        server.terminate()
        out, _ = server.communicate(timeout=30)
    wall = time.perf_counter() - t0
    spread = {
        k: [min(r[k]["alpha"] for r in local.values()), max(r[k]["alpha"] for r in local.values())]
        for k in KEYS
    }
    result = {
        "command": "python benchmarks/net_realtime.py",
        "realtime": cell.realtime_report(),
        "wall_s": round(wall, 1),
        "load_average_1min": {"before": load_before[0], "after": os.getloadavg()[0]},
        "cpus": os.cpu_count(),
        "server": json.loads(out.strip().splitlines()[-1]),
        "tracking_net_seed0": net_runs,
        "tracking_in_process_seeds0_4": local,
        "alpha_seed_spread_in_process": spread,
        "net_alpha_outside_spread_deg": {
            k: max(
                max(spread[k][0] - r[k]["alpha"], r[k]["alpha"] - spread[k][1], 0.0)
                for r in net_runs
            )
            for k in KEYS
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["realtime"], indent=2))


if __name__ == "__main__":
    main()
