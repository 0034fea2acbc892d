"""A fake with libmotioncapture's exact Python API (``connect(type, cfg)`` → an object with
``waitForNextFrame()`` and ``rigidBodies``: name → ``RigidBody(name, position, rotation)``,
``rotation`` with ``w, x, y, z``), and a ``--backend`` factory serving it, for the mocap tests."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from softarm.backends.mocap import MocapCell, mocap_cell
from softarm.backends.mocap_pose import BaseFrame, pose_of

R0 = 0.3479  # arm.radius_m of the default arm description


@dataclass
class Quaternion:
    w: float
    x: float
    y: float
    z: float


@dataclass
class RigidBody:
    name: str
    position: np.ndarray
    rotation: Quaternion


class FakeMotionCapture:
    """Frames at ``rate_hz`` of one body following ``angles(t)`` (t [s] since creation);
    the body is absent (occluded) while ``occluded(s)``; from ``frozen_after_s`` on the frames
    keep coming with the pose of that instant, bit for bit (a stalled tracker); no frames after
    ``silent_after_s``. The scenario's times s = j / ``rate_hz`` count frames j from creation,
    or from the frame :meth:`rebase` names (a run's first step: setting up a run takes a
    host-dependent time, e.g. the runner's ``gc.collect()``, during which the capture thread
    may not run). Frame k0 + j is the last one with s ≤ a scenario time, exactly."""

    def __init__(
        self, base: BaseFrame, angles: Any, rate_hz: float = 200.0,
        occluded: Any = lambda t: False, silent_after_s: float = math.inf,
        frozen_after_s: float = math.inf,
    ) -> None:  # fmt: skip
        self.base, self.angles, self.dt, self.rate_hz = base, angles, 1.0 / rate_hz, rate_hz
        self.occluded, self.silent_after_s = occluded, silent_after_s
        self.frozen_after_s = frozen_after_s
        self.t0 = time.perf_counter()
        self.k = 0
        self.k0 = 0  # the scenario's origin [frames]
        self.wake = threading.Event()  # set: a silent server speaks again
        self._bodies: dict[str, RigidBody] = {}

    def rebase(self) -> None:
        """Count the scenario's times from now: the frame due now by the wall clock, or the
        current one if the thread runs ahead (a starved thread then catches up to the origin
        before the scenario starts, instead of playing it in a burst)."""
        due = math.ceil((time.perf_counter() - self.t0) * self.rate_hz)
        self.k0 = max(self.k, due)

    def waitForNextFrame(self) -> None:
        self.k += 1
        t = self.k * self.dt
        s = (self.k - self.k0) / self.rate_hz  # exact for the scenario's times at frames
        while s > self.silent_after_s and not self.wake.wait(0.05):
            pass
        time.sleep(max(0.0, self.t0 + t - time.perf_counter()))
        wand = RigidBody("wand", np.zeros(3, dtype=np.float32), Quaternion(1.0, 0.0, 0.0, 0.0))
        self._bodies = {"wand": wand}  # another body, always seen
        if self.occluded(s):
            return
        frozen = (self.k0 + self.frozen_after_s * self.rate_hz) * self.dt
        a, b = self.angles(min(t, frozen))
        p, q = pose_of(a, b, R0, self.base)
        pos = np.asarray(p, dtype=np.float32)
        self._bodies["arm"] = RigidBody("arm", pos, Quaternion(*np.float32(q)))

    @property
    def rigidBodies(self) -> dict[str, RigidBody]:
        return self._bodies


def moving(t: float) -> tuple[float, float]:
    """A slow 0.5 Hz sine in α, β fixed [rad]: every frame's pose differs."""
    return 0.1 * math.sin(math.pi * t), -0.05


def fake_cell(
    cfg: Any, seed: int = 0, silent_after_s: float = math.inf,
    frozen_after_s: float = math.inf, **options: Any,
) -> MocapCell:  # fmt: skip
    """A ``--backend tests.mocap_fake:fake_cell`` factory: ``mocap_cell`` on a
    :class:`FakeMotionCapture` of the moving pose (``system``/``body`` preset)."""
    base = BaseFrame(**options.pop("base", {}))
    mc = FakeMotionCapture(
        base, moving, silent_after_s=silent_after_s, frozen_after_s=frozen_after_s
    )
    opts = {"system": "vicon", "body": "arm", "base": base.model_dump(), **options}
    cell = mocap_cell(cfg, seed, connect=lambda *a: mc, **opts)
    cell.fake = mc  # type: ignore[attr-defined]
    return cell
