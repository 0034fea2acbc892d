"""The link heartbeat (R6) on both ends, the real-time runner over the link, sim-server CLI."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm.cli import app
from softarm.net import protocol as P
from softarm.net.config import Net
from softarm.timing import Clock
from tests.net_support import (
    HOLD_BAR,
    RT_PRIORITY,
    free_socket,
    served_board,
    stop_time,
    supervised_run,
)

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime


def _states(sock, seconds: float) -> list[P.State]:
    out: list[P.State] = []
    end = time.perf_counter() + seconds
    sock.settimeout(0.02)
    while time.perf_counter() < end:
        try:
            msg = P.decode(sock.recv(600))
        except TimeoutError:
            continue
        if isinstance(msg, P.State):
            out.append(msg)
    return out


def _ack(sock, seconds: float = 3.0) -> P.State:
    """The first state message (the acknowledgement of a reset), waiting up to ``seconds``."""
    end = time.perf_counter() + seconds
    sock.settimeout(seconds)
    while time.perf_counter() < end:
        msg = P.decode(sock.recv(600))
        if isinstance(msg, P.State):
            return msg
    raise AssertionError("no state message")


def test_board_vents_when_setpoints_stop_and_stays_vented_until_reset() -> None:
    with served_board() as s:
        c = free_socket()
        c.connect(("127.0.0.1", s.cfg.net.port))
        c.send(P.encode(P.Reset(1, 0.0, (1.5, 1.5, 1.5), 0.5, 0, True, False, 0.0, False)))
        assert _ack(c).tick == 0
        for k in range(15):  # 0.3 s of setpoints at 50 Hz, then silence (the stack died)
            c.send(P.encode(P.Setpoint(2 + k, time.perf_counter(), (1.5, 1.5, 1.5), 0)))
            last = _states(c, 0.02)
        t_last = last[-1].bt
        after = _states(c, 0.6)
        vented = [st for st in after if st.vent]
        assert vented, "the board never vented"
        limit = s.cfg.net.heartbeat_timeout_s + 0.03  # timeout + a chunk + a step
        assert vented[0].bt - t_last <= limit + 0.05  # (scheduling slack on a loaded host)
        assert max(vented[-1].p) < 0.2  # exhausted to near atmosphere within 0.6 s
        c.send(P.encode(P.Setpoint(100, time.perf_counter(), (2.0, 2.0, 2.0), 0)))
        still = _states(c, 0.1)
        assert all(st.vent for st in still) and max(still[-1].p) < 0.2  # latched
        c.send(P.encode(P.Reset(101, 0.0, (1.0, 1.0, 1.0), 0.1, 1, False, True, 0.0, False)))
        ack = _ack(c)
        while ack.rst != 101:
            ack = _ack(c)
        assert not ack.vent  # a reset re-arms the board
        assert s.board.summary()["heartbeat_vents"] == 1
        assert s.board.stats.peak_pressure_bar <= 3.3
        c.close()


def _fake_board(sock, silent_after_s: float, vent: bool, done: threading.Event) -> None:
    """Acknowledges a reset, then streams states and frames at 200 Hz, then goes silent."""
    sock.settimeout(2.0)
    data, peer = sock.recvfrom(600)
    rst = P.decode(data)
    t0, k = time.perf_counter(), 0
    while not done.is_set():
        bt = k * 0.005
        if bt <= silent_after_s:
            p, u = (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)
            st = P.State(2 * k + 1, 0.0, rst.seq, 5 * k, bt, -1, 0.0, p, 0.0, False,
                         vent and bt > 0.2, 0, u)  # fmt: skip
            fr = P.Frame(2 * k + 2, 0.0, rst.seq, k, bt, 0.0, 0.0, True)
            for m in (st, fr):
                sock.sendto(P.encode(m), peer)
        k += 1
        time.sleep(max(0.0, t0 + k * 0.005 - time.perf_counter()))


def _against_fake_log(silent_after_s: float, vent: bool) -> Any:
    from softarm.simconfig import load_config

    sock = free_socket()
    cfg = load_config(overrides=[f"net.port={sock.getsockname()[1]}", RT_PRIORITY])
    done = threading.Event()
    th = threading.Thread(target=_fake_board, args=(sock, silent_after_s, vent, done))
    th.start()
    try:
        log, _ = supervised_run(cfg, 30)
    finally:
        done.set()
        th.join()
        sock.close()
    assert log.stopped
    assert any("valve-board link" in e["detail"] for e in log.events)
    return log


def test_stack_stops_on_a_silent_board_within_the_timeout() -> None:
    """What the stack guarantees, from its own per-step records (``info/link_*``, ``rt_*``):
    it stops at the first step whose measurement's newest board state is older than
    ``net.board_timeout_s`` (the step before saw a younger one), so that step's measurement,
    taken at its release, comes at most one period after the timeout ran out, plus the
    lateness of that step's wake-up (measured, ``rt_wake_late_s``). The board's own timing
    under load does not enter: the age counts from the last state's arrival. (The old bound,
    stop step time <= 0.2 + 0.1 + 0.02 + 0.05 s, counted from the board thread's schedule,
    which an unprivileged thread of the test process keeps only without load.)"""
    log = _against_fake_log(silent_after_s=0.2, vent=False)
    t, dt, timeout = stop_time(log), Clock().outer_dt, Net().board_timeout_s
    assert t is not None
    n = round(t / dt)
    age = log.info["link_state_age_s"]
    assert log.info["link_state_tick"][n] == 5 * round(0.2 / 0.005)  # the board's last state
    assert age[n - 1] <= timeout < age[n]
    assert age[n] <= timeout + dt + log.info["rt_wake_late_s"][n]


def test_stack_stops_when_the_board_reports_its_heartbeat_vent() -> None:
    """The stack stops at the first step whose measurement carries the board's vent flag (the
    fake board sets it after its tick 200)."""
    log = _against_fake_log(silent_after_s=10.0, vent=True)
    t = stop_time(log)
    assert t is not None
    n = round(t / Clock().outer_dt)
    vent, tick = log.info["link_vent"], log.info["link_state_tick"]
    assert vent[n] == 1 and vent[n - 1] == 0 and tick[n - 1] <= 200 < tick[n]


def test_realtime_run_over_the_link_reports_its_timing() -> None:
    with served_board() as s:
        log, backend = supervised_run(s.cfg, 50)
    assert not log.stopped, log.events
    rt = log.realtime
    assert rt["steps"] == 50 and set(rt) >= {"deadline_misses", "loop_latency_ms", "jitter_ms"}
    assert rt["e2e_latency_ms"]["median"] is not None
    assert np.all(log.info["rt_loop_latency_s"] >= 0)
    assert np.allclose(log.measured["p_bar"][-1], HOLD_BAR, atol=0.1)  # the loops track
    assert np.all(np.diff(log.measured["frame"][log.measured["valid"] > 0]) > 0)
    assert backend.realtime_columns and backend.counter.counts["ok"] > 200


def _model(path: Path) -> Path:
    from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

    ax = AxisModel(
        eta=ParamPolynomial((8.5,)),
        T=ParamPolynomial((0.01,)),
        d=ParamPolynomial((0.1,)),
        k=ParamPolynomial((-1.0, 10.0)),
    )
    LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax).save(path)
    return path


def test_sim_server_process_and_track_over_the_link(tmp_path: Path) -> None:
    """``softarm sim-server`` in a subprocess, ``softarm track --backend net`` in real time."""
    sock = free_socket()
    port = sock.getsockname()[1]
    sock.close()
    cmd = [sys.executable, "-m", "softarm.cli", "sim-server", "--set", f"net.port={port}"]
    server = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        assert server.stdout is not None
        assert "listening" in server.stdout.readline()
        args = ["track", "--backend", "net", "--model", str(_model(tmp_path / "m.json"))]
        args += ["--load-only", "--no-closed-loop-sine", "--set", f"net.port={port}"]
        res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run")])
        assert res.exit_code == 0, res.output
    finally:
        server.terminate()
        out, _ = server.communicate(timeout=20)
    import json

    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    rt = metrics["realtime"]
    assert rt["steps"] > 50 and rt["deadline_miss_fraction"] < 0.2
    assert metrics["rms_error_deg_with_load"]["alpha"] is not None, (metrics, out)
    assert math.isfinite(metrics["rms_error_deg_with_load"]["alpha"])
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["resets"] == 1 and summary["peak_pressure_bar"] <= 3.3


def test_sim_server_refuses_a_bad_link_fault() -> None:
    res = CliRunner().invoke(app, ["sim-server", "--link-fault", "loss=1.5"])
    assert res.exit_code == 2 and "loss" in res.output and "[0, 0.99]" in res.output


def test_track_without_a_board_fails_cleanly_with_exit_3(tmp_path: Path) -> None:
    sock = free_socket()  # bound, but nobody answers
    port = sock.getsockname()[1]
    args = ["track", "--backend", "net", "--model", str(_model(tmp_path / "m.json"))]
    args += ["--load-only", "--no-closed-loop-sine", "--out", str(tmp_path / "run")]
    args += ["--set", f"net.port={port}", "--set", "net.reset_timeout_s=0.3"]
    res = CliRunner().invoke(app, args)
    sock.close()
    assert res.exit_code == 3, res.output
    assert "did not acknowledge a reset" in res.output and "net.reset_timeout_s" in res.output


def test_unknown_backend_is_refused(tmp_path: Path) -> None:
    out = ["--out", str(tmp_path / "r")]
    res = CliRunner().invoke(app, ["track", "--backend", "serial", *out])
    assert res.exit_code == 2 and "--backend" in res.output
    res = CliRunner().invoke(
        app, ["track", "--backend", "net", "--backend-option", "port=80", *out]
    )
    assert res.exit_code == 2 and "port" in res.output and "1024" in res.output
