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
    ``silent_after_s``. The scenario's times s count from creation, or from the frame at which
    :meth:`rebase` was called (a run's first step: setting up a run takes a host-dependent
    time, e.g. the runner's ``gc.collect()``, during which the capture thread may not run)."""

    def __init__(
        self, base: BaseFrame, angles: Any, rate_hz: float = 200.0,
        occluded: Any = lambda t: False, silent_after_s: float = math.inf,
        frozen_after_s: float = math.inf,
    ) -> None:  # fmt: skip
        self.base, self.angles, self.dt = base, angles, 1.0 / rate_hz
        self.occluded, self.silent_after_s = occluded, silent_after_s
        self.frozen_after_s = frozen_after_s
        self.t0 = time.perf_counter()
        self.k = 0
        self.origin_s = 0.0
        self.wake = threading.Event()  # set: a silent server speaks again
        self._bodies: dict[str, RigidBody] = {}

    def rebase(self) -> None:
        """Count the scenario's times from the current frame."""
        self.origin_s = self.k * self.dt

    def waitForNextFrame(self) -> None:
        self.k += 1
        t = self.k * self.dt
        while t - self.origin_s > self.silent_after_s and not self.wake.wait(0.05):
            pass
        time.sleep(max(0.0, self.t0 + t - time.perf_counter()))
        wand = RigidBody("wand", np.zeros(3, dtype=np.float32), Quaternion(1.0, 0.0, 0.0, 0.0))
        self._bodies = {"wand": wand}  # another body, always seen
        if self.occluded(t - self.origin_s):
            return
        a, b = self.angles(min(t, self.origin_s + self.frozen_after_s))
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
