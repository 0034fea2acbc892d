"""The stack's side of the link to a networked valve board and motion capture (control side:
nothing here imports the twin).

:class:`NetBackend` implements the backend boundary over UDP (protocol v1, docs/protocol.md).
It is a real-time backend: :func:`softarm.runner.run` calls :meth:`NetBackend.send` at each
step and :meth:`NetBackend.receive` until the next release; :meth:`NetBackend.step` (send, then
one outer period) serves everything else, e.g. the stop sequence. :class:`NetCell` hands out
such backends so that every :mod:`softarm.pipeline` step runs unchanged over the link.

Stack-side watchdog (R6): when no state message has arrived for ``net.board_timeout_s``, or
the board reports its heartbeat vent, the measurement says ``link_ok=False`` and the supervisor
stops (its one stop path). A frozen or silent capture stream shows as a frame number that does
not advance, which the supervisor treats as stale (R4). Times in a :class:`Measurement` are on
the stack's clock since the reset; frame capture times are mapped onto it with the smallest
observed (receive − board time) offset.
"""

from __future__ import annotations

import math
import select
import socket
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Command, Measurement
from softarm.backends.net_steps import LinkSteps
from softarm.net import protocol as P
from softarm.net.config import Net
from softarm.timing import Clock

RESET_RETRY_S = 0.25  # a lost reset (or its acknowledgement) is sent again after this


class LinkError(RuntimeError):
    """The valve board did not acknowledge a reset in time (no run can start; the command line
    exits with code 3)."""


class NetBackend:
    """A valve board and motion capture at ``net.host:net.port`` (see the module docstring).

    Parameters
    ----------
    net : Net
        Address and time-outs of the link.
    clock : Clock
        The stack's clock (outer period 1/50 s).
    load_kg, with_object : float, bool
        Scene a simulated board builds (a mounted load [kg] or the object on the tray).
    """

    realtime = True

    def __init__(
        self, net: Net, clock: Clock, load_kg: float = 0.0, with_object: bool = False
    ) -> None:
        self.net, self.clock = net, clock
        self.rt_priority = net.rt_priority  # the runner's real-time loop runs at it
        self.load_kg, self.with_object = float(load_kg), bool(with_object)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect((net.host, net.port))
        self.sock.setblocking(False)
        self.counter = P.DropCounter()
        self.steps = LinkSteps()  # per-step timing of the current run (info/link_* columns)
        self.realtime_columns: list[dict[str, NDArray[np.float64]]] = []
        self.scheduling: set[str] = set()
        self.last_latency_s = math.nan
        self._seq = 0
        self._rst = -1
        self._trial = -1
        self._fresh = True
        self._t0 = time.perf_counter()
        self._state: P.State | None = None
        self._state_rx = 0.0
        self._frame: P.Frame | None = None
        self._offset = math.inf
        self._acked = -1
        self._pending = -1
        self._sp_ts = 0.0

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _send(self, msg: P.Message) -> None:
        try:
            self.sock.send(P.encode(msg))
        except OSError:  # e.g. ECONNREFUSED after the board's port closed
            self.counter.add("send_error")

    # --- receiving --------------------------------------------------------------------------
    def _drain(self) -> None:
        while True:
            try:
                data = self.sock.recv(P.MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.counter.add("socket_error")
                continue
            msg = self.counter.receive(data)
            if isinstance(msg, P.State | P.Frame) and msg.rst != self._rst:
                self._drop("foreign")
            elif isinstance(msg, P.State):
                self._on_state(msg)
            elif isinstance(msg, P.Frame):
                if self._frame is not None and msg.seq <= self._frame.seq:
                    self._drop("stale")
                else:
                    self._frame = msg
                    self.steps.frames_rx += 1
            elif msg is not None:
                self._drop("foreign")
            else:
                self.steps.dropped += 1

    def _drop(self, reason: str) -> None:
        self.counter.add(reason)
        self.steps.dropped += 1

    def _on_state(self, st: P.State) -> None:
        if self._state is not None and st.seq <= self._state.seq:
            self._drop("stale")
            return
        now = time.perf_counter()
        self._state, self._state_rx = st, now
        self.steps.states_rx += 1
        self._offset = min(self._offset, (now - self._t0) - st.bt)
        if st.ack > self._acked:
            self._acked = st.ack
            self.steps.acknowledged(st.ack, st.tick, now - self._t0)
            if st.ack == self._pending:
                self.last_latency_s = now - st.ack_ts

    def _wait(self, deadline: float, until_state: bool = False) -> None:
        while True:
            self._drain()
            left = deadline - time.perf_counter()
            if left <= 0 or (until_state and self._state is not None):
                return
            select.select([self.sock], [], [], left)

    # --- backend protocol -------------------------------------------------------------------
    def reset(
        self,
        setpoints_bar: NDArray[np.float64],
        settle_s: float = 2.0,
        *,
        trial: int | None = None,
        keep_state: bool = False,
    ) -> Measurement:
        """Ask the board to rest at the setpoints for ``settle_s`` [s] and restart at tick 0.

        Raises
        ------
        LinkError
            If the board does not acknowledge within ``net.reset_timeout_s``.
        """
        sp = np.asarray(setpoints_bar, dtype=float).reshape(3)
        self._trial = self._trial + 1 if trial is None else trial
        msg = P.Reset(
            self._next_seq(), time.perf_counter(), (float(sp[0]), float(sp[1]), float(sp[2])),
            float(settle_s), self._trial, self._fresh, keep_state, self.load_kg, self.with_object,
        )  # fmt: skip
        self._rst, self._state, self._frame, self._acked = msg.seq, None, None, -1
        give_up = time.perf_counter() + self.net.reset_timeout_s
        while self._state is None:
            if time.perf_counter() > give_up:
                raise LinkError(
                    f"valve board at {self.net.host}:{self.net.port} did not acknowledge a reset "
                    f"within net.reset_timeout_s={self.net.reset_timeout_s} s"
                )
            self._send(msg)
            self._t0 = time.perf_counter()
            self._wait(min(give_up, time.perf_counter() + RESET_RETRY_S), until_state=True)
        self._fresh = False
        self._t0, self._offset = self._state_rx, 0.0
        self.steps.start(self._seq + 1)
        return self._measurement()

    def release_origin(self, now: float) -> float:
        r"""When the real-time runner releases step 0 [s, perf_counter]: phased to the board.

        The board restarts its clock at tick 0 when it acknowledges a reset and then sends the
        state and frame of tick :math:`k` at :math:`t_\mathrm{ack} + k / f_\mathrm{inner}`.
        Step :math:`n` (tick :math:`n \cdot` ``clock.ratio``) is released at

        .. math:: t_n = t_\mathrm{ack} + \varphi + (n + m)\,\Delta t,

        :math:`\varphi` = ``net.release_phase_s`` (1 ms), :math:`\Delta t` = 1/50 s and
        :math:`m \ge 0` the fewest whole periods that put :math:`t_0` at or after ``now``
        (:math:`t_\mathrm{ack}` is the acknowledgement's arrival). The step's frame has then
        arrived (it is due at :math:`t_\mathrm{ack} + n\,\Delta t`), and its setpoint reaches
        the board before the next capture period's chunk (within :math:`5 - \varphi` ms,
        loop latency included), as in simulated time, where step n is read and commanded at the
        same tick. Released at ``now`` instead, the newest frame races the board's chunk, and
        the step reads the frame one capture period old when it loses (issue #15: 11 % of the
        steps of one trial at 0.1 ms of phase).
        """
        base = self._state_rx + self.net.release_phase_s
        dt = self.clock.outer_dt
        return base + max(0, math.ceil((now - base) / dt)) * dt

    def send(self, command: Command) -> None:
        """Send one setpoint message now (the board applies it at its next chunk)."""
        p = np.asarray(command.p_sp_bar, dtype=float).reshape(3)
        msg = P.Setpoint(
            self._next_seq(), time.perf_counter(), (float(p[0]), float(p[1]), float(p[2])),
            int(command.vacuum),
        )  # fmt: skip
        self._pending, self.last_latency_s = msg.seq, math.nan
        self._send(msg)
        self.steps.sent(msg.seq, msg.ts - self._t0, self.steps.n * self.clock.outer_dt)

    def receive(self, deadline: float) -> Measurement:
        """Handle datagrams until ``deadline`` [s, perf_counter]; the newest measurement."""
        self._wait(deadline)
        return self._measurement()

    def step(self, command: Command) -> Measurement:
        """Send ``command`` and return the measurement one outer period later."""
        self.send(command)
        return self.receive(time.perf_counter() + self.clock.outer_dt)

    def close(self) -> None:
        """Send zero setpoints (vent) and close the socket."""
        if self.sock.fileno() >= 0:
            for _ in range(3):
                self.send(Command(np.zeros(3)))
            self.sock.close()

    def step_timing(self, n: int) -> dict[str, NDArray[np.float64]]:
        """The current run's per-step link records, ``n`` rows (the real-time runner logs them
        as ``info/link_*``; columns: :mod:`softarm.backends.net_steps`)."""
        return self.steps.columns(n)

    def record_realtime(self, columns: dict[str, NDArray[np.float64]], scheduling: str) -> None:
        """Keep a run's per-step timing and scheduling (called by the real-time runner)."""
        self.realtime_columns.append(columns)
        self.scheduling.add(scheduling)

    # --- measurement ------------------------------------------------------------------------
    def _measurement(self) -> Measurement:
        now = time.perf_counter()
        st, fr = self._state, self._frame
        assert st is not None
        silent = now - self._state_rx > self.net.board_timeout_s
        if fr is None:
            frame, cap, a, b, ok = -1, -math.inf, math.nan, math.nan, False
        else:
            frame, cap, a, b, ok = fr.frame, fr.cap + self._offset, fr.a, fr.b, fr.ok
        t = now - self._t0
        self.steps.observed(st.tick, now - self._state_rx, frame, t - cap, st.vent)
        return Measurement(
            tick=st.tick,
            time_s=t,
            frame=frame,
            capture_time_s=cap,
            alpha_rad=a,
            beta_rad=b,
            valid=ok,
            p_bar=np.asarray(st.p, dtype=float),
            vacuum_bar=st.pv,
            tripped=st.trip,
            saturated_ticks=st.sat,
            valve_command=np.asarray(st.u, dtype=float),
            link_ok=not (silent or st.vent),
        )

    def link_summary(self) -> dict[str, Any]:
        """Datagram counts by outcome (``ok``, drop reasons, ``stale``, ``foreign`` …)."""
        return dict(self.counter.counts)


class NetCell:
    """A cell on the far end of the link: every backend is a :class:`NetBackend`.

    Parameters
    ----------
    net : Net
        Address and time-outs of the link.
    clock : Clock
        The stack's clock.
    """

    kind = "net"

    def __init__(self, net: Net, clock: Clock) -> None:
        self.net, self.clock = net, clock
        self.backends: list[NetBackend] = []

    @classmethod
    def from_config(cls, cfg: Any) -> NetCell:
        """From a resolved config (``net`` section and ``timing``)."""
        return cls(cfg.net, Clock(cfg.timing.inner_rate_hz, cfg.timing.outer_rate_hz))

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> NetBackend:
        """A new link session; the board builds the scene at the first reset."""
        b = NetBackend(self.net, self.clock, load_kg, with_object)
        self.backends.append(b)
        return b

    def reset(
        self, backend: Any, setpoints_bar: NDArray[Any], settle_s: float, trial: int
    ) -> Measurement:
        """Trial ``trial`` from rest, the slow state carried over."""
        assert isinstance(backend, NetBackend)
        return backend.reset(setpoints_bar, settle_s, trial=trial, keep_state=True)

    def observer(self, backend: Any) -> None:
        """No ground truth over the link."""
        return None

    def score(self, backend: Any) -> None:
        """Nobody judges a trial on the far end of the link."""
        return None

    def close(self) -> None:
        """Close every link session this cell handed out (each sends zero setpoints, i.e.
        vents, and closes its socket; one already closed is left alone). Idempotent; the
        command line calls it on every exit path (:mod:`softarm.backends.lifecycle`)."""
        for b in self.backends:
            b.close()

    def __enter__(self) -> NetCell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def realtime_report(self) -> dict[str, Any]:
        """Timing of every real-time run so far (see :func:`softarm.realtime.summarize`)."""
        from softarm.realtime import summarize

        runs = [c for b in self.backends for c in b.realtime_columns]
        if not runs:
            return {}
        cols = {k: np.concatenate([r[k] for r in runs]) for k in runs[0]}
        sched = sorted({s for b in self.backends for s in b.scheduling})
        out = summarize(cols, self.clock.outer_dt, ", ".join(sched))
        counts: dict[str, int] = {}
        for b in self.backends:
            for k, v in b.counter.counts.items():
                counts[k] = counts.get(k, 0) + v
        return {**out, "runs": len(runs), "received": counts}


def net_cell(cfg: Any, seed: int = 0, **options: Any) -> NetCell:
    """The ``--backend net`` factory: a :class:`NetCell` on ``cfg.net``, with
    ``--backend-option`` values (``host=…``, ``port=…``, time-outs) overriding its fields.

    ``seed`` is the board's business (``softarm sim-server --seed``) and unused here.

    Raises
    ------
    ValueError
        An unknown option or a value out of range, naming it.
    """
    from pydantic import ValidationError

    try:
        net = Net.model_validate({**cfg.net.model_dump(), **options})
    except ValidationError as exc:
        bad = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise ValueError(f"net option {bad}") from None
    return NetCell(net, Clock(cfg.timing.inner_rate_hz, cfg.timing.outer_rate_hz))
