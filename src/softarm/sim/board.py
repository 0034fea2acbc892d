"""The twin served as a virtual valve board and motion-capture stream, in real time (simulation
side of the link; the stack's side is :mod:`softarm.backends.net`).

The board advances the twin (:class:`~softarm.sim.backend.SimBackend`, built like
:class:`~softarm.sim.cell.TwinCell` builds it) in wall-clock-paced chunks of one
motion-capture period (5 inner ticks = 5 ms at 1 kHz / 200 Hz): the 1 kHz pressure loops run
inside each chunk on the newest accepted setpoint. After each chunk it sends a ``st`` state
message and a ``mc`` frame (the twin's newest available frame, so its capture latency is the
twin's). A reset is simulated as fast as it computes (the rest at the setpoints is simulated
time); the board clock restarts at tick 0 when the reset is acknowledged. The reports inside a
stack period carry the loops' own pressure samples, so that the twin draws its noise as when
stepped once per stack period: with every setpoint applied at its tick, a trial over the link
is the in-process trial of the same seed, bit for bit (``fresh_sample`` of
:meth:`~softarm.sim.backend.SimBackend.step`; per-step link timing: ``info/link_*``).

Heartbeat (R6): when no valid setpoint has arrived for ``net.heartbeat_timeout_s`` of wall
time, the board vents (all setpoints 0, i.e. the loops exhaust; vacuum kept on if it was on, an
ejection ends) and stays vented until the next reset. Malformed, stale (sequence not above the
newest), duplicated and foreign datagrams are dropped and counted.
"""

from __future__ import annotations

import gc
import math
import select
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from softarm.backends.base import Command, Measurement, Vacuum
from softarm.net import protocol as P
from softarm.realtime import fifo_priority
from softarm.sim.backend import SimBackend
from softarm.sim.cell import TwinCell
from softarm.sim.linkfaults import LinkFaults, Shaper

MAX_LAG_S = 0.1  # a board further behind the wall clock than this skips ahead (resync)


class BoardCrash(RuntimeError):
    """The ``crash_at_s`` link fault fired (the server process should end at once)."""


@dataclass
class BoardStats:
    """What the board did, for the server's summary (pressures in bar gauge)."""

    chunks: int = 0
    overruns: int = 0
    resyncs: int = 0
    scheduling: str = "default"
    resets: int = 0
    setpoints: int = 0
    vents: int = 0
    peak_pressure_bar: float = 0.0
    vent_times_s: list[float] = field(default_factory=list)
    vent_after_s: list[float] = field(default_factory=list)
    scores: list[dict[str, Any]] = field(default_factory=list)


def board_config(cfg: Any) -> Any:
    """The config with the twin stepped once per motion-capture period (the board's chunk)."""
    timing = cfg.timing.model_copy(update={"outer_rate_hz": cfg.twin.mocap.rate_hz})
    return cfg.model_copy(update={"timing": timing})


class VirtualBoard:
    """The twin behind a UDP socket (protocol v1), paced by ``time.perf_counter``.

    Parameters
    ----------
    cfg : SimConfig
        Simulation config (``twin.*``, timing, pressure loops, ``net``).
    seed : int
        Seed of the twin (as :class:`TwinCell`).
    faults : LinkFaults
        Link faults to inject.
    sock : socket.socket, optional
        A bound UDP socket (default: bind ``net.host:net.port``).
    """

    def __init__(
        self, cfg: Any, seed: int = 0, faults: LinkFaults | None = None, sock: Any = None
    ) -> None:
        self.cfg = board_config(cfg)
        self.net = cfg.net
        self.cell = TwinCell(self.cfg, seed)
        self.period_s = 1.0 / cfg.twin.mocap.rate_hz
        self.window = cfg.twin.mocap.rate_hz // cfg.timing.outer_rate_hz  # chunks per step
        self.faults = faults or LinkFaults()
        self.shaper = Shaper(self.faults)
        self.sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if sock is None:
            self.sock.bind((self.net.host, self.net.port))
        self.sock.setblocking(False)
        self.counter = P.DropCounter()
        self.stats = BoardStats()
        self.arm: SimBackend | None = None
        self.peer: Any = None
        self._scene: tuple[float, bool] | None = None
        self._rst = -1
        self._trial = -1
        self._to_score = False
        self._sp_seq = -1
        self._sp_ts = 0.0
        self._sp = np.zeros(3)
        self._vac = Vacuum.OFF
        self._last_sp_wall = 0.0
        self._vented = False
        self._seq = 0
        self._window: deque[tuple[int, np.ndarray]] = deque(maxlen=max(1, self.window))
        self._stalled = False
        self._meas: Measurement | None = None
        self._release = 0.0
        self.cell.backend().reset(np.zeros(3), 0.01)  # compile the twin before serving

    # --- receiving --------------------------------------------------------------------------
    def _drain(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(P.MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.counter.add("socket_error")
                continue
            if self.shaper.lost():
                continue
            msg = self.counter.receive(data)
            if isinstance(msg, P.Reset):
                self._on_reset(msg, addr)
            elif isinstance(msg, P.Setpoint):
                self._on_setpoint(msg, addr)
            elif msg is not None:
                self.counter.add("foreign")

    def _on_setpoint(self, msg: P.Setpoint, addr: Any) -> None:
        if self.arm is None or addr != self.peer:
            self.counter.add("foreign")
        elif msg.seq <= self._sp_seq or msg.seq <= self._rst:
            self.counter.add("stale")
        else:
            self._sp_seq, self._sp_ts = msg.seq, msg.ts
            self._sp = np.clip(np.asarray(msg.p, dtype=float), 0.0, None)
            self._vac = Vacuum(msg.vac)
            self._last_sp_wall = time.perf_counter()
            self.stats.setpoints += 1

    def _on_reset(self, msg: P.Reset, addr: Any) -> None:
        if addr == self.peer and msg.seq <= self._rst:
            self.counter.add("stale")
            if msg.seq == self._rst:
                self._send_state()  # the acknowledgement was lost: repeat it
            return
        self.score_trial()  # the previous trial, before its arm is reset or replaced
        scene = (msg.load, msg.obj)
        if msg.new or self.arm is None or scene != self._scene:
            self.arm = self.cell.backend(load_kg=msg.load, with_object=msg.obj)
            self._scene = scene
        sp = np.asarray(msg.p, dtype=float)
        gc.collect()  # between trials; the loop itself runs with the collector off
        self._meas = self.arm.reset(sp, msg.settle, trial=msg.trial, keep_state=msg.keep)
        self.peer, self._rst, self._trial = addr, msg.seq, msg.trial
        self._to_score = msg.obj
        self._sp, self._vac, self._sp_seq, self._sp_ts = sp, Vacuum.OFF, -1, 0.0
        self._vented, self._stalled = False, False
        self._window.clear()
        self._last_sp_wall = time.perf_counter()
        self._release = self._last_sp_wall + self.period_s  # tick 0 is now
        self.stats.resets += 1
        self._send_frame(self._meas)
        self._send_state()

    # --- sending ----------------------------------------------------------------------------
    def _emit(self, msg: P.Message) -> None:
        self.shaper.push(P.encode(msg), time.perf_counter())

    def _flush(self) -> None:
        for data in self.shaper.due(time.perf_counter()):
            try:
                self.sock.sendto(data, self.peer)
            except OSError:
                self.counter.add("send_error")

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _send_state(self) -> None:
        m = self._meas
        if m is None:
            return
        sat = sum(s for s, _ in self._window) if self._window else m.saturated_ticks
        u = np.mean([v for _, v in self._window], axis=0) if self._window else m.valve_command
        u = np.clip(np.nan_to_num(u), -1.0, 1.0)
        p = np.clip(np.nan_to_num(m.p_bar, nan=0.0), -1.0, P.MAX_PRESSURE_FIELD_BAR)
        pv = float(np.clip(np.nan_to_num(m.vacuum_bar), -1.5, P.MAX_PRESSURE_FIELD_BAR))
        st = P.State(
            self._next_seq(), time.perf_counter(), self._rst, m.tick, m.time_s, self._sp_seq,
            self._sp_ts, (float(p[0]), float(p[1]), float(p[2])), pv, m.tripped, self._vented,
            int(sat), (float(u[0]), float(u[1]), float(u[2])),
        )  # fmt: skip
        self._emit(st)
        self._flush()

    def _send_frame(self, m: Measurement) -> None:
        if m.time_s >= self.faults.mocap_silent_at_s:
            return
        a, b = m.alpha_rad, m.beta_rad
        ok = bool(m.valid) and math.isfinite(a) and math.isfinite(b) and max(abs(a), abs(b)) < 3
        fr = P.Frame(
            self._next_seq(), time.perf_counter(), self._rst, m.frame, m.capture_time_s,
            a if ok else math.nan, b if ok else math.nan, ok,
        )  # fmt: skip
        self._emit(fr)

    # --- the experiment's score (never sent to the stack) ------------------------------------
    def score_trial(self) -> None:
        """Judge the trial since the last reset once, if its scene has the object and it ran
        (the twin's verdict, :meth:`softarm.sim.cell.TwinCell.score`, kept in
        ``stats.scores`` and the server's summary; the stack never receives it). Called when the
        setpoints stop (the heartbeat vent: the stack has ended the trial), at the next reset and
        at the summary."""
        if not self._to_score or self.arm is None or self.arm.tick == 0:
            return
        self._to_score = False
        sc = self.cell.score(self.arm)
        if sc is None:
            return
        self.stats.scores.append(
            {
                "trial": self._trial,
                "success": sc.success,
                "cause": sc.cause,
                "landing_offset_m": sc.landing_offset_m,
            }
        )

    # --- the real-time loop -----------------------------------------------------------------
    def _heartbeat(self, now: float) -> None:
        if not self._vented and now - self._last_sp_wall > self.net.heartbeat_timeout_s:
            self.score_trial()  # before the vent moves the arm: the trial ended with its setpoints
            self._vented = True
            self.stats.vents += 1
            assert self._meas is not None
            self.stats.vent_times_s.append(self._meas.time_s)
            self.stats.vent_after_s.append(now - self._last_sp_wall)

    def _chunk(self) -> None:
        """One motion-capture period of the twin on the current (or vented) setpoints."""
        assert self.arm is not None
        self._drain()  # a late wake-up must see the setpoints that came meanwhile
        self._heartbeat(time.perf_counter())
        sp, vac = self._sp, self._vac
        if self._vented:
            sp, vac = np.zeros(3), Vacuum.ON if self._vac is Vacuum.ON else Vacuum.OFF
        # a fresh pressure sample only at the stack's period ends: the twin's noise stream is
        # then the in-process run's (SimBackend.step), the link's timing the only difference
        ticks = self.arm.clock.ratio
        period_end = (self.arm.tick + ticks) % (ticks * max(1, self.window)) == 0
        m = self.arm.step(Command(sp, vac), fresh_sample=period_end)
        self._meas = m
        self._window.append((m.saturated_ticks, np.asarray(m.valve_command, dtype=float)))
        self.stats.chunks += 1
        self.stats.peak_pressure_bar = max(self.stats.peak_pressure_bar, self.arm.max_pressure_bar)
        self._send_frame(m)
        self._send_state()
        if m.time_s >= self.faults.crash_at_s:
            raise BoardCrash(f"link fault: crash at board time {m.time_s:.3f} s")
        if not self._stalled and m.time_s >= self.faults.stall_at_s:
            self._stalled = True
            time.sleep(self.faults.stall_s)  # frozen: nothing in, nothing out, no ticks

    def serve(self, duration_s: float = math.inf, stop: Any = None) -> None:
        """Run until ``duration_s`` [s wall] passed or ``stop()`` is true.

        Raises
        ------
        BoardCrash
            When the ``crash_at_s`` fault fires (the socket is closed first).
        """
        end = time.perf_counter() + duration_s
        self._release = time.perf_counter()
        was_enabled = gc.isenabled()
        gc.collect()
        gc.disable()
        try:
            with fifo_priority(self.net.rt_priority) as sched:
                self.stats.scheduling = sched
                self._serve(end, stop)
        finally:
            if was_enabled:
                gc.enable()

    def _serve(self, end: float, stop: Any) -> None:
        while True:
            self._wait(end)
            if time.perf_counter() >= end or (stop is not None and stop()):
                return
            if self.arm is not None and self.peer is not None:
                try:
                    self._chunk()
                except BoardCrash:
                    self.sock.close()
                    raise
            self._release += self.period_s
            now = time.perf_counter()
            if now > self._release + self.period_s:
                self.stats.overruns += 1  # behind: the next chunks run back to back
            if self._release < now - MAX_LAG_S:  # far behind (stalled): give up that time
                self.stats.resyncs += 1
                self._release = now

    def _wait(self, until: float) -> None:
        """Handle datagrams (and release delayed ones) until ``until`` or the release time,
        whichever is first; a reset moves the release time to one chunk after it."""
        while True:
            now = time.perf_counter()
            if now >= min(until, self._release):
                return
            wake = min(until, self._release, self.shaper.next_release())
            select.select([self.sock], [], [], max(0.0, wake - now))
            self._drain()
            if self.peer is not None:
                self._flush()

    def summary(self) -> dict[str, Any]:
        """Counts and the peak pressure, for the server's exit report."""
        self.score_trial()
        s = self.stats
        return {
            "chunks": s.chunks,
            "overruns": s.overruns,
            "resyncs": s.resyncs,
            "scheduling": s.scheduling,
            "resets": s.resets,
            "setpoints_accepted": s.setpoints,
            "heartbeat_vents": s.vents,
            "vent_times_s": s.vent_times_s,
            "vent_after_s": s.vent_after_s,
            "peak_pressure_bar": s.peak_pressure_bar,
            "received": dict(self.counter.counts),
            "link_faults_injected": dict(self.shaper.injected),
            "scores": s.scores,
        }
