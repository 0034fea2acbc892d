"""Supervisor of the 50 Hz loop: limits, motion-capture watchdog, one safe-stop path.

It sits in :func:`softarm.runner.run` between the backend and the policy. It sees only
measurements and commands (what real hardware offers).

States
------
RUNNING
    Normal operation. A single missing or rejected frame changes nothing except that the
    policy receives it flagged invalid (it holds its last angle and freezes its integrators).
DEGRADED
    No good frame for two or more outer steps, but for at most ``hold_time_s``: the last
    command is held (learning and integrators are frozen because the policy sees invalid
    frames). ``recover_frames`` consecutive good frames return to RUNNING.
STOPPED
    A protective stop (latched until :meth:`Supervisor.rearm`). Causes: the frame gap exceeded
    ``hold_time_s``, a measured angle past the limit + margin, a valve-board trip, a lost link
    to the valve board (``Measurement.link_ok`` false: silent board or heartbeat vent), a non-finite
    or malformed command, an exception. The setpoints ramp linearly to zero (vent) over
    ``vent_ramp_s``; the gripper command is kept, so a held load is not dropped by the stop.

Leaks
    At a steady pressure (within 0.05 bar of its setpoint) a sealed chamber needs no flow, so a
    valve command that stays open toward the supply (its mean over ``leak_time_s`` above
    ``leak_command``) means air escapes: a ``leak_suspected`` event per chamber (no stop).

Invalid samples
    Non-finite angles, a frame number that did not advance (frozen stream), and impossible jumps
    (angular rate above ``max_rate_deg_s`` between good frames) are rejected and count as
    missing (angles and radius handed on as NaN). No non-finite value ever leaves the
    supervisor in a command (checked every step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Command, Measurement


class State(StrEnum):
    RUNNING = "running"
    DEGRADED = "degraded"
    STOPPED = "stopped"


@dataclass(frozen=True)
class SupervisorConfig:
    """Limits and timing of the supervisor (angles in degrees, pressures in bar gauge)."""

    max_pressure_bar: float = 3.0
    angle_limit_deg: float = 75.0
    angle_margin_deg: float = 5.0
    hold_time_s: float = 0.15
    recover_frames: int = 3
    max_rate_deg_s: float = 1500.0
    vent_ramp_s: float = 0.2
    outer_dt_s: float = 0.02
    leak_command: float = 0.08
    leak_time_s: float = 0.5

    def __post_init__(self) -> None:
        checks = [
            ("max_pressure_bar", self.max_pressure_bar > 0, "> 0"),
            ("angle_limit_deg", 0 < self.angle_limit_deg <= 180, "in (0, 180]"),
            ("angle_margin_deg", self.angle_margin_deg >= 0, ">= 0"),
            ("hold_time_s", self.hold_time_s >= self.outer_dt_s, f">= {self.outer_dt_s}"),
            ("recover_frames", self.recover_frames >= 1, ">= 1"),
            ("max_rate_deg_s", self.max_rate_deg_s > 0, "> 0"),
            ("vent_ramp_s", self.vent_ramp_s > 0, "> 0"),
        ]
        for name, ok, rule in checks:
            if not ok:
                raise ValueError(f"supervisor.{name}={getattr(self, name)} must be {rule}")


@dataclass
class Event:
    """Something the supervisor did, for the run log."""

    time_s: float
    kind: str
    detail: str = ""


@dataclass
class Supervisor:
    """Watchdog and limits; see the module docstring for the behaviour."""

    config: SupervisorConfig = field(default_factory=SupervisorConfig)
    state: State = State.RUNNING
    events: list[Event] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    _last_frame: int = -(10**9)
    _last_good: tuple[float, float, float] | None = None  # time, alpha, beta
    _good_run: int = 0
    _missing_run: int = 0
    _last_sp: NDArray[np.float64] | None = None
    _stop_sp: NDArray[np.float64] | None = None
    _stop_time: float = 0.0
    stop_reason: str = ""
    _leak_mean: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    leaks: set[int] = field(default_factory=set)

    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def _event(self, t: float, kind: str, detail: str = "") -> None:
        self.events.append(Event(t, kind, detail))

    def protective_stop(self, t: float, reason: str) -> None:
        """Enter STOPPED (latched) and start the vent ramp from the last command."""
        if self.state is State.STOPPED:
            return
        self.state = State.STOPPED
        self.stop_reason = reason
        self._stop_time = t
        self._stop_sp = None if self._last_sp is None else self._last_sp.copy()
        self._event(t, "protective_stop", reason)

    def rearm(self, t: float) -> bool:
        """Deliberate re-arm after a stop: allowed once ``recover_frames`` good frames came."""
        if self.state is not State.STOPPED or self._good_run < self.config.recover_frames:
            return False
        self.state = State.RUNNING
        self._event(t, "rearm")
        return True

    # --- measurements ---------------------------------------------------------------------
    def observe(self, m: Measurement) -> Measurement:
        """Validate a measurement; returns it with ``valid`` cleared if it was rejected."""
        c = self.config
        t = m.time_s
        if m.tripped:
            self.protective_stop(t, "valve board tripped on over-pressure")
        if not m.link_ok:
            self.protective_stop(t, "valve-board link lost (silent board or heartbeat vent)")
        self._watch_leaks(m)
        reason = ""
        finite = math.isfinite(m.alpha_rad) and math.isfinite(m.beta_rad)
        if not m.valid or not finite:
            reason = "missing" if not m.valid else "non_finite"
        elif m.frame <= self._last_frame:
            reason = "stale"
        elif self._last_good is not None:
            t0, a0, b0 = self._last_good
            dt = max(m.capture_time_s - t0, c.outer_dt_s / 4)
            jump = math.degrees(max(abs(m.alpha_rad - a0), abs(m.beta_rad - b0)))
            if jump > c.max_rate_deg_s * dt:
                reason = "jump"
        if not reason:
            lim = c.angle_limit_deg + c.angle_margin_deg
            if max(abs(math.degrees(m.alpha_rad)), abs(math.degrees(m.beta_rad))) > lim:
                self.protective_stop(t, f"angle beyond {lim:g} deg")
            self._last_frame = m.frame
            self._last_good = (m.capture_time_s, m.alpha_rad, m.beta_rad)
            self._good_run += 1
            self._missing_run = 0
            if self.state is State.DEGRADED and self._good_run >= c.recover_frames:
                self.state = State.RUNNING
                self._event(t, "recovered")
            return m
        self._count(reason)
        self._good_run = 0
        self._missing_run += 1
        gap = t - (self._last_good[0] if self._last_good is not None else 0.0)
        if self.state is not State.STOPPED:
            if gap > c.hold_time_s:
                self.protective_stop(t, f"motion capture lost for {gap:.3f} s ({reason})")
            elif self._missing_run >= 2 and self.state is State.RUNNING:
                self.state = State.DEGRADED
                self._event(t, "degraded", reason)
        return replace(m, valid=False, alpha_rad=math.nan, beta_rad=math.nan, radius_m=math.nan)

    def _watch_leaks(self, m: Measurement) -> None:
        if self._last_sp is None or self.state is State.STOPPED:
            return
        a = min(1.0, self.config.outer_dt_s / self.config.leak_time_s)
        u = np.asarray(m.valve_command, dtype=float)
        steady = np.abs(np.asarray(m.p_bar, dtype=float) - self._last_sp) < 0.05
        self._leak_mean = np.where(steady, self._leak_mean + a * (u - self._leak_mean), 0.0)
        for i in np.flatnonzero(self._leak_mean > self.config.leak_command):
            if int(i) not in self.leaks:
                self.leaks.add(int(i))
                self._count("leak_suspected")
                self._event(m.time_s, "leak_suspected", f"bellows {'ABC'[int(i)]}")

    # --- commands -------------------------------------------------------------------------
    def vent_command(self, t: float, vacuum: Command | None = None) -> Command:
        """The stop sequence: setpoints ramp linearly to zero over ``vent_ramp_s``."""
        start = self._stop_sp if self._stop_sp is not None else np.zeros(3)
        frac = min(1.0, max(0.0, (t - self._stop_time) / self.config.vent_ramp_s))
        sp = start * (1.0 - frac)
        vac = vacuum.vacuum if vacuum is not None else Command(sp).vacuum
        return Command(sp, vac)

    def command(self, t: float, cmd: Command | None) -> Command:
        """Filter the policy's command: clamp, hold while degraded, vent when stopped."""
        if self.state is not State.STOPPED and cmd is not None:
            sp = np.asarray(cmd.p_sp_bar, dtype=float)
            if sp.shape != (3,) or not np.all(np.isfinite(sp)):
                self._count("bad_command")
                self.protective_stop(t, f"non-finite or malformed command {sp!r}")
        if self.state is State.STOPPED:
            out = self.vent_command(t, cmd)
        elif self.state is State.DEGRADED and self._last_sp is not None:
            out = Command(
                self._last_sp.copy(),
                cmd.vacuum if cmd is not None else Command(self._last_sp).vacuum,
            )
        else:
            assert cmd is not None
            sp = np.clip(np.asarray(cmd.p_sp_bar, dtype=float), 0.0, self.config.max_pressure_bar)
            if np.any(sp != np.asarray(cmd.p_sp_bar)):
                self._count("clamped")
            out = Command(sp, cmd.vacuum)
        if not np.all(np.isfinite(out.p_sp_bar)):  # invariant: never reached by construction
            raise AssertionError("supervisor produced a non-finite command")
        if self.state is not State.STOPPED:
            self._last_sp = np.asarray(out.p_sp_bar, dtype=float).copy()
        return out
