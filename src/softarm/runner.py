"""The one 50 Hz loop of softarm.

At outer step n (time t_n = n / outer_rate) the runner hands the newest measurement to the
policy (controller, open-loop experiment, learning trial…), checks the command (finite, three
setpoints), sends it to the backend and logs both. The backend holds the command over the outer
period and returns the measurement at its end (timing contract: :mod:`softarm.timing`).

Policies see only :class:`~softarm.backends.base.Measurement`; an optional ``observer`` (the
simulated backend's ground truth) is logged in separate ``truth`` channels and never reaches the
policy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Backend, Command, Measurement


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


def check_command(cmd: Command) -> NDArray[np.float64]:
    """Refuse a command with non-finite or missing setpoints (R5: nothing non-finite reaches a
    valve); returns the setpoints as a float array."""
    sp = np.asarray(cmd.p_sp_bar, dtype=float)
    if sp.shape != (3,):
        raise UnsafeCommandError(f"command.p_sp_bar must have 3 entries, got shape {sp.shape}")
    if not np.all(np.isfinite(sp)):
        raise UnsafeCommandError(f"command.p_sp_bar is not finite: {sp}")
    return sp


def run(
    backend: Backend,
    policy: Policy,
    n_steps: int,
    initial_setpoints_bar: NDArray[np.float64],
    settle_s: float = 2.0,
    observer: Callable[[], dict[str, float]] | None = None,
    on_step: Callable[[int], None] | None = None,
    reset: Callable[[], Measurement] | None = None,
) -> RunLog:
    """Run ``n_steps`` outer steps of ``policy`` on ``backend`` and return the log.

    The log has ``n_steps`` rows: row n holds the measurement the policy saw at t_n and the
    command it sent. On any exception the backend is vented (setpoints 0) before re-raising.
    ``reset`` replaces the default ``backend.reset(initial_setpoints_bar, settle_s)``.
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    meas = reset() if reset is not None else backend.reset(initial_setpoints_bar, settle_s)
    mcols, ccols, icols, tcols = _Columns(), _Columns(), _Columns(), _Columns()
    times = []
    try:
        for n in range(n_steps):
            t = backend.clock.outer_time(n)
            cmd, info = policy.command(n, t, meas)
            sp = check_command(cmd)
            times.append(t)
            _measured_row(mcols, meas)
            ccols.add("p_sp_bar", sp)
            ccols.add("vacuum", float(int(cmd.vacuum)))
            for k, v in info.items():
                icols.add(k, v)
            if observer is not None:
                for k, v in observer().items():
                    tcols.add(k, v)
            meas = backend.step(cmd)
            if on_step is not None:
                on_step(n)
    except BaseException:
        backend.step(Command(np.zeros(3)))
        raise
    return RunLog(
        time_s=np.asarray(times),
        measured=mcols.arrays(),
        command=ccols.arrays(),
        info=icols.arrays(),
        truth=tcols.arrays(),
    )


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
