"""The serial valve-board link end to end through a pseudo-terminal pair: the virtual board
(sim/board.py's logic behind the serial framing) in a thread, the stack through pyserial.

Setpoints reach the board and states come back, the latency self-test, the heartbeat (R6) on
both ends: the board vents when the serial peer goes silent, the stack stops when the board
does; bytes that are not frames on the line are dropped and counted, and the run goes on.
Time limits carry the same 0.05 s of slack for a loaded host as the UDP link's tests.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("serial", reason="the serial extra is not installed (softarm[serial])")

from typer.testing import CliRunner

from softarm.backends.serial import SerialCell, serial_cell
from softarm.cli import app
from softarm.net import protocol as P
from softarm.net.serial_link import SerialLink, echo_latency, open_serial
from softarm.runner import RunLog, run
from softarm.sim.board import BoardCrash, VirtualBoard
from softarm.sim.linkfaults import LinkFaults
from softarm.sim.serial_board import PtyPort, serial_board
from softarm.simconfig import SimConfig, load_config
from softarm.supervisor import Supervisor, SupervisorConfig
from tests.net_support import HOLD_BAR, RT_PRIORITY, Hold, stop_time
from tests.test_net_link import _model

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime

SLACK_S = 0.05


@contextmanager
def served(faults: LinkFaults | None = None) -> Iterator[tuple[VirtualBoard, PtyPort, SimConfig]]:
    """A virtual board serving on a new pseudo-terminal in a thread until the block ends."""
    cfg = load_config(overrides=[RT_PRIORITY])
    board, port = serial_board(cfg, 0, faults)
    stop = threading.Event()

    def serve() -> None:
        try:
            board.serve(stop=stop.is_set)
        except BoardCrash:
            pass

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        yield board, port, cfg
    finally:
        stop.set()
        th.join(timeout=5)
        port.close()


def _hold(cell: SerialCell, cfg: SimConfig, steps: int) -> tuple[RunLog, Any]:
    backend = cell.backend()
    sup = Supervisor(SupervisorConfig(max_pressure_bar=cfg.safety.max_pressure_bar))
    try:
        return run(backend, Hold(), steps, HOLD_BAR, 0.2, supervisor=sup), backend
    finally:
        backend.close()


def test_setpoints_reach_the_board_and_states_come_back() -> None:
    with served() as (board, port, cfg):
        cell = serial_cell(cfg, port=port.slave_path)
        log, backend = _hold(cell, cfg, 50)
        log2, _ = _hold(cell, cfg, 10)  # a second session on the same line
        cell.close()
    assert not log.stopped and not log2.stopped, (log.events, log2.events)
    assert board.stats.setpoints >= 60 and board.stats.resets == 2
    assert np.allclose(log.measured["p_bar"][-1], HOLD_BAR, atol=0.1)  # the loops track
    assert np.all(np.diff(log.measured["frame"][log.measured["valid"] > 0]) > 0)
    assert log.realtime["steps"] == 50 and log.realtime["e2e_latency_ms"]["median"] is not None
    assert backend.counter.counts["ok"] > 200


def test_latency_self_test_against_the_board() -> None:
    with served() as (_, port, _cfg):
        link = SerialLink(open_serial(port.slave_path, 2_000_000))
        res = echo_latency(link, count=200, size=64, timeout_s=1.0)
        link.close()
    assert res["lost"] == 0 and res["count"] == 200
    assert 0 < res["median_s"] <= res["p99_s"] <= res["max_s"] < 0.1


def _states(ch: Any, seconds: float) -> list[P.State]:
    out: list[P.State] = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        try:
            msg = P.decode(ch.recv(600))
        except BlockingIOError:
            time.sleep(0.002)
            continue
        if isinstance(msg, P.State):
            out.append(msg)
    return out


def test_board_vents_when_the_serial_peer_goes_silent() -> None:
    with served() as (board, port, cfg):
        # this raw peer stands in for the stack; what is timed is the board's heartbeat, not
        # the peer's writes, which may wait for the pseudo-terminal's kernel buffer on a loaded
        # machine (a 10 ms write timeout failed once), so they get 0.2 s
        ch = SerialLink(open_serial(port.slave_path, 2_000_000, write_timeout_s=0.2)).channel()
        ch.send(P.encode(P.Reset(1, 0.0, (1.5, 1.5, 1.5), 0.5, 0, True, False, 0.0, False)))
        assert _states(ch, 1.0)
        for k in range(15):  # 0.3 s of setpoints at 50 Hz, then silence
            ch.send(P.encode(P.Setpoint(2 + k, time.perf_counter(), (1.5, 1.5, 1.5), 0)))
            last = _states(ch, 0.02)
        after = _states(ch, 0.6)
        vented = [st for st in after if st.vent]
        assert vented, "the board never vented"
        limit = cfg.net.heartbeat_timeout_s + 0.03  # timeout + a chunk + a step
        assert vented[0].bt - last[-1].bt <= limit + SLACK_S
        assert max(vented[-1].p) < 0.2  # exhausted
        assert board.summary()["heartbeat_vents"] == 1
        ch.link.close()


def test_stack_stops_when_the_serial_board_dies() -> None:
    """The board crashes (its end of the line closes): the stack's watchdog stops within
    board_timeout_s + a step; the dead port is counted, never raised."""
    at = 0.4
    with served(LinkFaults(crash_at_s=at)) as (_, port, cfg):
        cell = serial_cell(cfg, port=port.slave_path)
        log, backend = _hold(cell, cfg, 50)
        summary = backend.link_summary()
        cell.close()
    t = stop_time(log)
    assert log.stopped and t is not None
    assert at - SLACK_S <= t <= at + cfg.net.board_timeout_s + 0.02 + SLACK_S, log.events
    assert any("valve-board link" in e["detail"] for e in log.events)
    assert summary.get("ok", 0) > 50


def test_garbage_on_the_line_is_dropped_and_the_run_goes_on() -> None:
    """Random bytes written into the line towards the stack during a run (e.g. noise):
    counted as framing drops, no exception, no stop."""
    with served() as (_, port, cfg):
        cell = serial_cell(cfg, port=port.slave_path)
        rng = np.random.default_rng(4)
        done = threading.Event()

        def noise() -> None:
            while not done.is_set():
                try:
                    os.write(port.fd, rng.bytes(int(rng.integers(1, 200))))
                except BlockingIOError:
                    pass
                time.sleep(0.01)

        th = threading.Thread(target=noise, daemon=True)
        th.start()
        try:
            log, backend = _hold(cell, cfg, 50)
        finally:
            done.set()
            th.join()
        summary = backend.link_summary()
        cell.close()
    assert not log.stopped, log.events
    assert sum(v for k, v in summary.items() if k.startswith("frame_")) >= 20, summary
    assert summary["ok"] > 150


def test_sim_server_serial_and_track_over_the_line_with_mcap(tmp_path: Path) -> None:
    """``softarm sim-server --serial`` in a subprocess, ``softarm track --backend serial
    --mcap`` in real time; ``serial-latency`` against the same board."""
    cmd = [sys.executable, "-m", "softarm.cli", "sim-server", "--serial", "--set", RT_PRIORITY]
    server = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        assert server.stdout is not None
        line = server.stdout.readline()
        assert "listening on /dev/" in line, line
        path = line.split("listening on ")[1].split()[0]
        res = CliRunner().invoke(
            app, ["serial-latency", "--port", path, "--count", "100", "--timeout", "1"]
        )
        assert res.exit_code == 0, res.output
        lat = json.loads(res.output.strip().splitlines()[-1])
        assert lat["lost"] == 0 and 0 < lat["median_ms"] <= lat["p99_ms"]
        args = ["track", "--backend", "serial", "--backend-option", f"port={path}"]
        args += ["--model", str(_model(tmp_path / "m.json")), "--load-only"]
        args += ["--no-closed-loop-sine", "--mcap", "--out", str(tmp_path / "run")]
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 0, res.output
    finally:
        server.terminate()
        out, _ = server.communicate(timeout=20)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["realtime"]["steps"] > 50
    assert math.isfinite(metrics["rms_error_deg_with_load"]["alpha"]), (metrics, out)
    assert sorted((tmp_path / "run").glob("*.mcap"))
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["resets"] == 1 and summary["peak_pressure_bar"] <= 3.3


def test_serial_backend_with_a_bad_port_exits_2(tmp_path: Path) -> None:
    args = ["track", "--backend", "serial", "--backend-option", "port=/nonexistent/tty"]
    args += ["--model", str(_model(tmp_path / "m.json")), "--out", str(tmp_path / "run")]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2 and "port=/nonexistent/tty" in res.output, res.output
    res = CliRunner().invoke(app, [*args[:4], "--backend-option", "baud=12", *args[4:]])
    assert res.exit_code == 2 and "baud" in res.output, res.output
    assert "Traceback" not in res.output
