"""The backend boundary: 50 Hz pressure setpoints in, measurements out.

This is the interface real hardware offers as well (valve board with its 1 kHz pressure loops,
motion capture, vacuum ejector): ``reset``, ``step(command) -> measurement``, ``close``. The
simulated backend implements it on the twin; ground truth from the twin goes to separate
channels (``SimBackend.truth``), never into a :class:`Measurement`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from softarm.timing import Clock


class Vacuum(IntEnum):
    """Gripper command: ejector off, vacuum on, or the ejection (purge) pulse."""

    OFF = 0
    ON = 1
    EJECT = 2


@dataclass(frozen=True)
class Command:
    """One outer-step command.

    Attributes
    ----------
    p_sp_bar : ndarray, shape (3,)
        Pressure setpoints of bellows A, B, C [bar gauge], held until the next command.
    vacuum : Vacuum
        Gripper command.
    """

    p_sp_bar: NDArray[np.float64]
    vacuum: Vacuum = Vacuum.OFF


@dataclass(frozen=True)
class Measurement:
    """What the stack may know at an outer step.

    Attributes
    ----------
    tick : int
        Inner tick at which the measurement is taken.
    time_s : float
        ``tick / inner_rate`` [s].
    frame : int
        Motion-capture frame number of the newest available frame (−1: none yet).
    capture_time_s : float
        When that frame was captured [s] (its age is ``time_s − capture_time_s``).
    alpha_rad, beta_rad : float
        Measured angles [rad]; NaN when the frame is invalid (dropout).
    valid : bool
        Whether the frame holds angles.
    p_bar : ndarray, shape (3,)
        Measured bellows pressures [bar gauge].
    vacuum_bar : float
        Measured suction-cup pressure [bar gauge] (negative: vacuum).
    tripped : bool
        The valve board vented on over-pressure (latched until reset).
    saturated_ticks : int
        Inner ticks of the last step in which a valve command saturated.
    valve_command : ndarray, shape (3,)
        Mean valve command of each pressure loop over the last step, in [-1, 1] (valve-board
        telemetry; a persistent opening at a steady pressure means a leak).
    link_ok : bool
        The link to the valve board is alive: its state messages arrive and it has not vented
        on its heartbeat (always true in simulation; False is a protective stop, R6).
    radius_m : float
        Measured radius R [m]: the distance from the joint centre (pivot) to the tip, i.e. the
        arm's elongation (``--backend mocap`` measures it from the rigid body's pose); NaN when
        the frame is invalid or the backend does not measure it (the twin's and the valve
        board's capture streams report the angles only).
    """

    tick: int
    time_s: float
    frame: int
    capture_time_s: float
    alpha_rad: float
    beta_rad: float
    valid: bool
    p_bar: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    vacuum_bar: float = 0.0
    tripped: bool = False
    saturated_ticks: int = 0
    valve_command: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    link_ok: bool = True
    radius_m: float = math.nan


class Backend(Protocol):
    """Anything the 50 Hz runner can drive: the twin, a fake, or a real arm."""

    clock: Clock

    def reset(self, setpoints_bar: NDArray[np.float64], settle_s: float = 2.0) -> Measurement:
        """Bring the arm to rest at the given setpoints and restart the clock at tick 0."""
        ...

    def step(self, command: Command) -> Measurement:
        """Apply ``command`` for one outer period and return the measurement at its end."""
        ...

    def close(self) -> None:
        """Vent and release resources (idempotent: a pipeline step closes the backends it is
        done with, and the command line closes every cell's backends again on every exit
        path, see :func:`softarm.backends.lifecycle.close_cells`)."""
        ...
