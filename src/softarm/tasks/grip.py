r"""The grip as the stack measures it: the cup pressure through a hysteresis detector.

:class:`GripDetector` turns the measured cup pressure :math:`p_v` [bar gauge, 50 Hz] into a grip
flag; :func:`measure_grip` replays a cycle's logged pressure against the plan (seal, loss in
transit, release) with the motion capture's frame validity (:class:`MeasuredGrip`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softarm.backends.base import Vacuum
from softarm.runner import RunLog
from softarm.tasks.cycle import Cycle
from softarm.tasks.learning import preroll_samples

MIN_VALID_FRAMES = 0.8  # below this fraction of valid motion-capture frames a trial is void


class GripDetector:
    """Grip from the measured cup pressure :math:`p_v` [bar gauge], with hysteresis.

    Gripped once :math:`p_v < p_{on}`, released once :math:`p_v > p_{off}`
    (:math:`p_{on} < p_{off}`); a non-finite sample changes nothing.
    """

    def __init__(self, on_bar: float, off_bar: float) -> None:
        if not on_bar < off_bar:
            raise ValueError("grip_on_bar must be below grip_off_bar")
        self.on, self.off = on_bar, off_bar
        self.gripped = False

    def update(self, pv_bar: float) -> bool:
        """Feed one sample; returns whether the grip is held after it."""
        if math.isfinite(pv_bar):
            if not self.gripped and pv_bar < self.on:
                self.gripped = True
            elif self.gripped and pv_bar > self.off:
                self.gripped = False
        return self.gripped


@dataclass(frozen=True)
class MeasuredGrip:
    """What the stack measured of one cycle: grip (cup pressure) and motion-capture validity.

    Attributes
    ----------
    sealed : bool
        A grip was measured before the release phase.
    lost : bool
        After it, the grip was measured gone before the release phase with the vacuum on.
    released : bool
        The grip was measured gone after the release phase began (True if never gripped).
    frames_valid : float
        Fraction of valid motion-capture frames over the cycle (pre-roll excluded).
    """

    sealed: bool
    lost: bool
    released: bool
    frames_valid: float

    @property
    def deviation(self) -> str | None:
        """The first measured deviation from the plan, or None."""
        if not self.sealed:
            return "missed_pick"
        if self.lost:
            return "load_lost"
        if not self.released:
            return "not_released"
        if self.frames_valid < MIN_VALID_FRAMES:
            return "mocap_invalid"
        return None


def measure_grip(log: RunLog, cycle: Cycle, on_bar: float, off_bar: float) -> MeasuredGrip:
    """Replay the logged cup pressure through a :class:`GripDetector` against the plan.

    ``log`` row n is trajectory sample n; the release phase starts at the (E) phase.
    """
    t = cycle.trajectory
    n = t.n_samples
    release = t.phase("E").start
    det = GripDetector(on_bar, off_bar)
    sealed = lost = released = False
    for k, pv in enumerate(log.measured["vacuum_bar"][:n]):
        held = det.update(float(pv))
        if k < release:
            if held:
                sealed = True
            elif sealed and cycle.vacuum[k] == Vacuum.ON:
                lost = True
        elif sealed and not held:
            released = True
    pre = preroll_samples(t)
    frames = log.measured["valid"][pre:n] > 0.5
    return MeasuredGrip(
        sealed, lost, released or not sealed, float(np.mean(frames)) if frames.size else 0.0
    )
