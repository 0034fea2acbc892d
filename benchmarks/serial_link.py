"""The serial valve-board link in real time through a pseudo-terminal (issue #15 adapters).

``softarm sim-server --serial`` runs in its own process and serves the twin on a new
pseudo-terminal. This process first runs the latency self-test (``echo_latency``: echo round
trips of 64 and 256 bytes, one at a time). It then runs a supervised 50 Hz hold for
``--seconds`` through :class:`softarm.backends.serial.SerialCell`. Both loops run at
``SCHED_FIFO`` ``--priority`` where that is permitted. The script writes
``benchmarks/results/serial_link.json``: the round-trip percentiles, the run's deadline misses,
its loop and end-to-end latency, the frame and datagram counts, the server's summary and the
machine's load average. A pseudo-terminal has no line rate, so these figures are the software
path's. A UART adds the bytes' transmission time: about 1.9 ms for a 190-byte `st` frame at
1 Mbaud.

Run: ``python benchmarks/serial_link.py`` (about a minute).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

import sim_server
from softarm.backends.base import Command
from softarm.backends.serial import serial_cell
from softarm.net.serial_link import echo_latency
from softarm.runner import run
from softarm.simconfig import load_config
from softarm.supervisor import Supervisor, SupervisorConfig

OUT = Path(__file__).parent / "results" / "serial_link.json"
HOLD_BAR = np.array([1.2, 1.0, 1.1])


class Hold:
    """Constant setpoints [bar]."""

    def command(self, step: int, time_s: float, meas: Any) -> tuple[Command, dict[str, float]]:
        return Command(HOLD_BAR.copy()), {}


def _ms(res: dict[str, Any]) -> dict[str, Any]:
    return {k.replace("_s", "_ms") if k.endswith("_s") else k: (
        round(v * 1e3, 4) if k.endswith("_s") else v) for k, v in res.items()}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--priority", type=int, default=10)
    ap.add_argument("--echoes", type=int, default=2000)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    prio = f"net.rt_priority={args.priority}"
    server, path = sim_server.start("--serial", "--set", prio)
    load_before = os.getloadavg()[0]
    cfg = load_config(overrides=[prio])
    try:
        cell = serial_cell(cfg, port=path)
        echo = {f"{n}_bytes": _ms(echo_latency(cell.link, args.echoes, n)) for n in (64, 256)}
        backend = cell.backend()
        sup = Supervisor(SupervisorConfig(max_pressure_bar=cfg.safety.max_pressure_bar))
        t0 = time.perf_counter()
        steps = int(args.seconds * cfg.timing.outer_rate_hz)
        log = run(backend, Hold(), steps, HOLD_BAR, 0.5, supervisor=sup)
        wall = time.perf_counter() - t0
        backend.close()
        counts = backend.link_summary()
        cell.close()
    finally:
        server.terminate()
        out, _ = server.communicate(timeout=30)
    result = {
        "command": "python benchmarks/serial_link.py",
        "cpus": os.cpu_count(),
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "echo_round_trip": echo,
        "hold_run": {
            "stopped": log.stopped,
            "events": log.events,
            "wall_s": round(wall, 1),
            "realtime": log.realtime,
            "received": counts,
            "final_pressure_error_bar": np.abs(log.measured["p_bar"][-1] - HOLD_BAR).tolist(),
        },
        "server": json.loads(out.strip().splitlines()[-1]),
    }
    print(json.dumps({"echo": echo, "realtime": log.realtime}, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
