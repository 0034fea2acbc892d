"""The one 50 Hz loop of softarm.

At outer step n (time t_n = n / outer_rate) the runner hands the newest measurement to the
policy (controller, open-loop experiment, learning trial…), checks the command (finite, three
setpoints), sends it to the backend and logs both. The backend holds the command over the outer
period and returns the measurement at its end (timing contract: :mod:`softarm.timing`).

Policies see only :class:`~softarm.backends.base.Measurement`; an optional ``observer`` (the
simulated backend's ground truth) is logged in separate ``truth`` channels and never reaches the
policy.

With a :class:`~softarm.supervisor.Supervisor`, every measurement is validated before the policy
sees it and every command is filtered (clamped, held while degraded, vented when stopped). All
ways a run can end early (an exception in the policy, Ctrl-C, SIGTERM turned into SystemExit by
the CLI, a protective stop) go through the same stop sequence: the setpoints ramp to zero over
the supervisor's vent time, then the exception, if any, is re-raised.

Real-time mode (``realtime=True``, the default for a backend whose ``realtime`` attribute is
true, e.g. :class:`softarm.backends.net.NetBackend`): the same loop paced by the wall clock
(:class:`softarm.realtime.Pacer`). Step n is released at ``t0 + n·dt``, ``t0`` being the start
of the loop or, for a backend with ``release_origin(now)``, the time it returns (phased to the
backend's measurement stream, e.g. :meth:`softarm.backends.net.NetBackend.release_origin`); a
backend with
``send``/``receive`` gets the command at once and is read at the next release, any other is
stepped and the loop sleeps until the next release. Garbage collection is collected before and
disabled during the loop; with a backend's ``rt_priority`` > 0 the loop runs at that
``SCHED_FIFO`` priority where permitted. The per-step timing is logged as ``info/rt_*``
columns and summarised in :attr:`RunLog.realtime`; a backend with
``record_realtime(columns, scheduling)`` receives them, and one with ``step_timing(n)`` adds
its own per-step records (e.g. the link's ``info/link_*``, :mod:`softarm.backends.net_steps`).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Backend, Command, Measurement
from softarm.realtime import Pacer, fifo_priority, sleep_until, summarize
from softarm.supervisor import State, Supervisor


class Policy(Protocol):
    """Anything that turns a measurement into a command at 50 Hz."""

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        """Return the command for outer step ``step`` and named values to log with it."""
        ...


class UnsafeCommandError(RuntimeError):
    """A policy produced a command that must never reach the valves (non-finite, wrong shape)."""


@dataclass
class RunLog:
    """Signals of one run at the outer rate, as arrays (filled by :func:`run`).

    ``measured`` holds what the backend reported (angles in rad, pressures in bar gauge),
    ``command`` what was sent, ``info`` what the policy logged, ``truth`` the observer's ground
    truth (empty on hardware). All arrays share the time base ``time_s``.
    """

    time_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    measured: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    command: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    info: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    truth: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    stopped: bool = False
    realtime: dict[str, Any] = field(default_factory=dict)

    def tail(self, start: int) -> RunLog:
        """The rows from ``start`` on, with the time base shifted so row ``start`` is t = 0."""

        def cut(d: dict[str, NDArray[np.float64]]) -> dict[str, NDArray[np.float64]]:
            return {k: v[start:] for k, v in d.items()}

        t0 = self.time_s[start] if self.time_s.size > start else 0.0
        return RunLog(
            time_s=self.time_s[start:] - t0,
            measured=cut(self.measured),
            command=cut(self.command),
            info=cut(self.info),
            truth=cut(self.truth),
            events=[{**e, "time_s": e["time_s"] - t0} for e in self.events],
            stopped=self.stopped,
            realtime=self.realtime,
        )


class _Columns:
    def __init__(self) -> None:
        self.cols: dict[str, list[Any]] = {}

    def add(self, name: str, value: Any) -> None:
        self.cols.setdefault(name, []).append(value)

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        return {k: np.asarray(v, dtype=float) for k, v in self.cols.items()}


def _measured_row(cols: _Columns, m: Measurement) -> None:
    cols.add("alpha_rad", m.alpha_rad)
    cols.add("beta_rad", m.beta_rad)
    cols.add("valid", float(m.valid))
    cols.add("frame", float(m.frame))
    cols.add("capture_time_s", m.capture_time_s)
    cols.add("p_bar", np.asarray(m.p_bar, dtype=float))
    cols.add("vacuum_bar", m.vacuum_bar)
    cols.add("tripped", float(m.tripped))
    cols.add("saturated_ticks", float(m.saturated_ticks))
    cols.add("valve_command", np.asarray(m.valve_command, dtype=float))


def check_command(cmd: Command) -> NDArray[np.float64]:
    """Refuse a command with non-finite or missing setpoints (R5: nothing non-finite reaches a
    valve); returns the setpoints as a float array."""
    sp = np.asarray(cmd.p_sp_bar, dtype=float)
    if sp.shape != (3,):
        raise UnsafeCommandError(f"command.p_sp_bar must have 3 entries, got shape {sp.shape}")
    if not np.all(np.isfinite(sp)):
        raise UnsafeCommandError(f"command.p_sp_bar is not finite: {sp}")
    return sp


def _stop_sequence(
    backend: Backend, supervisor: Supervisor | None, t: float, reason: str
) -> list[dict[str, Any]]:
    """Vent: ramp the setpoints to zero (over the supervisor's vent time) and record it."""
    sup = supervisor if supervisor is not None else Supervisor()
    sup.protective_stop(t, reason)
    n = max(1, round(sup.config.vent_ramp_s / backend.clock.outer_dt)) + 1
    for k in range(n):
        backend.step(sup.vent_command(t + k * backend.clock.outer_dt))
    return [{"time_s": t, "kind": "stop_sequence", "detail": reason, "steps": n}]


def _exchange(backend: Backend, cmd: Command, pacer: Pacer | None, n: int) -> Measurement:
    """Send step ``n``'s command; the measurement now (simulated time) or at the next release."""
    if pacer is None:
        return backend.step(cmd)
    send, receive = getattr(backend, "send", None), getattr(backend, "receive", None)
    if send is not None and receive is not None:
        send(cmd)
        pacer.sent(n)
        meas: Measurement = receive(pacer.release(n + 1))
    else:
        meas = backend.step(cmd)
        pacer.sent(n)
        sleep_until(pacer.release(n + 1))
    pacer.acknowledged(float(getattr(backend, "last_latency_s", math.nan)))
    return meas


class _RealTime:
    """The real-time mode's set-up around one run: garbage collection collected before the
    reset and off until the end, the optional ``SCHED_FIFO`` priority, the pacer, and the
    hand-over of the timing to the backend (``record_realtime``)."""

    def __init__(self, backend: Backend, realtime: bool | None) -> None:
        self.backend = backend
        self.on = bool(getattr(backend, "realtime", False)) if realtime is None else realtime
        self.gc_was_enabled = gc.isenabled()
        self.pacer: Pacer | None = None
        self.scheduling = ExitStack()
        self.sched_name = "default"

    def reset(self, reset: Callable[[], Measurement]) -> Measurement:
        """Reset the backend; in real time, collect first (the board then expects the first
        setpoint promptly), keep the collector off, and wait for the reset already at the loop's
        priority (the arrival of the acknowledgement is the origin of a backend's
        ``release_origin``: received late by a loaded host, it would shift every release)."""
        if self.on:
            gc.collect()
            gc.disable()
            priority = int(getattr(self.backend, "rt_priority", 0))
            self.sched_name = self.scheduling.enter_context(fifo_priority(priority))
        try:
            return reset()
        except BaseException:
            self.scheduling.close()
            self._restore_gc()
            raise

    def start(self) -> Pacer | None:
        """Step 0 is released now, or at the backend's ``release_origin(now)`` when it has one
        (real time: the loop sleeps until then); None in simulated time."""
        if self.on:
            self.pacer = Pacer(self.backend.clock.outer_dt)
            self.pacer.scheduling = self.sched_name
            origin = getattr(self.backend, "release_origin", None)
            self.pacer.start(None if origin is None else origin(time.perf_counter()))
            sleep_until(self.pacer.release(0))
        return self.pacer

    def _restore_gc(self) -> None:
        if self.on and self.gc_was_enabled:
            gc.enable()

    def step_timing(self, n: int) -> dict[str, NDArray[np.float64]]:
        """The backend's own per-step records of the run's ``n`` steps (real time only)."""
        timing = getattr(self.backend, "step_timing", None)
        if self.pacer is None or timing is None:
            return {}
        return dict(timing(n))

    def finish(self) -> None:
        """Restore scheduling and the collector; give the timing to the backend."""
        if self.pacer is None:
            return
        self.scheduling.close()
        self._restore_gc()
        record = getattr(self.backend, "record_realtime", None)
        if record is not None:
            record(self.pacer.arrays(), self.pacer.scheduling)


def run(
    backend: Backend,
    policy: Policy,
    n_steps: int,
    initial_setpoints_bar: NDArray[np.float64],
    settle_s: float = 2.0,
    observer: Callable[[], dict[str, float]] | None = None,
    on_step: Callable[[int], None] | None = None,
    reset: Callable[[], Measurement] | None = None,
    supervisor: Supervisor | None = None,
    realtime: bool | None = None,
) -> RunLog:
    """Run ``n_steps`` outer steps of ``policy`` on ``backend`` and return the log.

    The log has ``n_steps`` rows: row n holds the measurement the policy saw at t_n (after the
    supervisor's validation) and the command sent. ``reset`` replaces the default
    ``backend.reset(initial_setpoints_bar, settle_s)``. On any exception the stop sequence runs
    before the exception propagates. ``realtime`` paces the loop by the wall clock (default:
    the backend's ``realtime`` attribute; see the module docstring).
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    rt = _RealTime(backend, realtime)
    meas = rt.reset(reset or (lambda: backend.reset(initial_setpoints_bar, settle_s)))
    cols = _Columns(), _Columns(), _Columns(), _Columns()
    mcols, ccols, icols, tcols = cols
    times: list[float] = []
    events: list[dict[str, Any]] = []
    t = 0.0
    pacer = rt.start()
    try:
        for n in range(n_steps):
            if pacer is not None:
                pacer.woke(n)
            t = backend.clock.outer_time(n)
            seen = supervisor.observe(meas) if supervisor is not None else meas
            info: dict[str, float] = {}
            if supervisor is not None and supervisor.state is State.STOPPED:
                cmd = supervisor.command(t, None)
            else:
                cmd, info = policy.command(n, t, seen)
                cmd = supervisor.command(t, cmd) if supervisor is not None else cmd
            sp = check_command(cmd)
            times.append(t)
            _measured_row(mcols, seen)
            ccols.add("p_sp_bar", sp)
            ccols.add("vacuum", float(int(cmd.vacuum)))
            if supervisor is not None:
                icols.add("supervisor_state", float(list(State).index(supervisor.state)))
            for k, v in info.items():
                icols.add(k, v)
            if observer is not None:
                for k, v in observer().items():
                    tcols.add(k, v)
            meas = _exchange(backend, cmd, pacer, n)
            if on_step is not None:
                on_step(n)
    except BaseException as exc:
        events += _stop_sequence(backend, supervisor, t, f"{type(exc).__name__}: {exc}")
        raise
    finally:
        rt.finish()
    log = _build_log(times, cols, events, supervisor, pacer)
    log.info.update(rt.step_timing(len(times)))
    return log


def _build_log(
    times: list[float],
    cols: tuple[_Columns, _Columns, _Columns, _Columns],
    events: list[dict[str, Any]],
    supervisor: Supervisor | None,
    pacer: Pacer | None,
) -> RunLog:
    """The run's signals as a :class:`RunLog` (supervisor events first, ``rt_*`` columns)."""
    mcols, ccols, icols, tcols = cols
    if supervisor is not None:
        events = [
            {"time_s": e.time_s, "kind": e.kind, "detail": e.detail} for e in supervisor.events
        ] + events
    info = _pad(icols, len(times))
    realtime: dict[str, Any] = {}
    if pacer is not None:
        rt_cols = pacer.arrays()
        info.update(rt_cols)
        realtime = summarize(rt_cols, pacer.period_s, pacer.scheduling)
    return RunLog(
        time_s=np.asarray(times),
        measured=mcols.arrays(),
        command=ccols.arrays(),
        info=info,
        truth=tcols.arrays(),
        events=events,
        stopped=supervisor is not None and supervisor.state is State.STOPPED,
        realtime=realtime,
    )


def _pad(cols: _Columns, n: int) -> dict[str, NDArray[np.float64]]:
    """Policy values as arrays; rows where a stopped supervisor skipped the policy are NaN."""
    out = {}
    for k, v in cols.cols.items():
        arr = np.asarray(v, dtype=float)
        if k != "supervisor_state" and arr.shape[0] < n:
            pad = np.full((n - arr.shape[0], *arr.shape[1:]), np.nan)
            arr = np.concatenate([arr, pad])
        out[k] = arr
    return out


def sim_observer(backend: Any) -> Callable[[], dict[str, float]]:
    """Observer logging the simulated arm's ground truth (for tests, plots, success checks)."""

    def observe() -> dict[str, float]:
        t = backend.truth
        return {
            "alpha_rad": t.alpha_rad,
            "beta_rad": t.beta_rad,
            "tip_alpha_rad": t.tip_alpha_rad,
            "tip_beta_rad": t.tip_beta_rad,
            "radius_m": t.radius_m,
            "p_a_bar": float(t.p_bar[0]),
            "p_b_bar": float(t.p_bar[1]),
            "p_c_bar": float(t.p_bar[2]),
            "vacuum_bar": t.vacuum_bar,
            "attached": float(t.attached),
            "collision": float(t.collision),
            "load_kg": t.load_kg,
        }

    return observe
