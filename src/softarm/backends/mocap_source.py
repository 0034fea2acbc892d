"""The capture thread of ``--backend mocap``: the newest pose of one rigid body from
libmotioncapture (the ``mocap`` extra, PyPI ``motioncapture``), with its error counts.

:class:`MocapSource` runs the library's blocking ``waitForNextFrame()`` in a daemon thread and
keeps the newest :class:`CaptureSample`: a frame number counted here (the library reports none),
the receive time [s, ``time.perf_counter``] and (α, β, R) from
:func:`softarm.backends.mocap_pose.spherical_of`.

What the thread takes, and counts (:meth:`MocapSource.counts`, written to the run's
``metrics.json`` under ``realtime.capture`` and printed when the command ends):

``frames``
    Numbered frames: our body, or other bodies without ours.
``occluded``
    Numbered frames without our body (other bodies seen): an invalid sample.
``implausible``
    Numbered frames whose pose :func:`~softarm.backends.mocap_pose.spherical_of` rejects
    (non-finite, non-unit quaternion, radius off R0, orientation against position): invalid.
``empty``
    Library frames without any body: no frame (the VRPN client polls every ≈10 ms and reports
    nothing between updates; the Vicon client leaves occluded bodies out).
``repeated``
    Library frames whose pose of our body is bit-identical to the previous one: a stalled
    tracker re-sending its last pose. A real rigid body's pose carries sensor noise in every
    component, so it never repeats bit for bit. Such a frame is not numbered: the frame number
    stays, and the supervisor treats the stream as stale (R4: degraded after two outer steps, a
    protective stop once no new pose came for ``hold_time_s``), exactly as a frozen frame number
    of the board's ``mc`` stream.
``library_errors``
    Exceptions raised by the library's client (a lost server, a broken connection). The thread
    counts them and carries on after 10 ms.
``gaps``, ``max_interval_s``
    Arrival intervals between non-empty frames longer than twice the median of the last 32
    (lost frames can only be inferred from arrival times: the library reports no frame
    numbers), and the longest interval [s].
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from softarm.backends.mocap_pose import BaseFrame, Spherical, spherical_of
from softarm.net.protocol import DropCounter

COUNTS = ("frames", "occluded", "implausible", "empty", "repeated", "library_errors", "gaps")
GAP_FACTOR = 2.0  # an arrival interval above this times the median interval is a gap
GAP_WINDOW = 32  # intervals in the running median


@dataclass(frozen=True)
class CaptureSample:
    """One frame of the tracked body: number, receive time [s, ``time.perf_counter``], pose."""

    frame: int
    rx_s: float
    pose: Spherical


def library_connect(
    system: str, hostname: str, timeout_s: float = 5.0, extra: dict[str, str] | None = None
) -> Any:
    """``motioncapture.connect(system, {"hostname": hostname, **extra})``, given up after
    ``timeout_s`` [s] (some of the library's clients wait for their server forever).

    Raises
    ------
    RuntimeError
        If the ``mocap`` extra is missing, the library refuses (unknown type, no server) or
        does not answer in time.
    """
    try:
        import motioncapture
    except ImportError:
        raise RuntimeError("motion capture needs: pip install 'softarm[mocap]'") from None
    out: list[Any] = []

    def go() -> None:
        try:
            out.append(motioncapture.connect(system, {"hostname": hostname, **(extra or {})}))
        except RuntimeError as exc:
            out.append(exc)

    th = threading.Thread(target=go, name="mocap-connect", daemon=True)
    th.start()
    th.join(timeout_s)
    if not out:
        raise RuntimeError(f"no {system} server answered at {hostname} within {timeout_s} s")
    if isinstance(out[0], RuntimeError):
        raise RuntimeError(f"motioncapture.connect({system!r}): {out[0]}")
    return out[0]


def _pose_key(rb: Any) -> bytes:
    """The reported pose's exact bits (position, then ``w, x, y, z``)."""
    q = rb.rotation
    raw = [*np.asarray(rb.position, dtype=np.float64).reshape(-1), q.w, q.x, q.y, q.z]
    return np.asarray(raw, dtype=np.float64).tobytes()


class MocapSource:
    """The newest pose of one rigid body from a libmotioncapture object (module docstring).

    Parameters
    ----------
    mc : object
        What ``motioncapture.connect`` returns: ``waitForNextFrame()`` and ``rigidBodies``
        (name → body with ``position`` (3 floats, m) and ``rotation`` (``w, x, y, z``)).
    body : str
        The rigid body's name.
    base : BaseFrame
        Calibration of the arm in the capture frame.
    r0_m : float
        ``arm.radius_m`` of the arm description (plausibility of R).
    now : callable, optional
        The receive clock [s] (default ``time.perf_counter``, the stack's clock).
    """

    def __init__(
        self, mc: Any, body: str, base: BaseFrame, r0_m: float,
        now: Callable[[], float] = time.perf_counter,
    ) -> None:  # fmt: skip
        self.mc, self.body, self.base, self.r0_m, self.now = mc, body, base, r0_m, now
        self.latest: CaptureSample | None = None
        self.frames = 0
        self.counter = DropCounter()
        self.max_interval_s = 0.0
        self._intervals: deque[float] = deque(maxlen=GAP_WINDOW)
        self._last_rx = math.nan
        self._last_key = b""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _arrived(self, rx: float) -> None:
        """Arrival statistics of a non-empty frame (``gaps``, ``max_interval_s``)."""
        dt = rx - self._last_rx
        self._last_rx = rx
        if not math.isfinite(dt):
            return
        self.max_interval_s = max(self.max_interval_s, dt)
        if len(self._intervals) >= 4 and dt > GAP_FACTOR * statistics.median(self._intervals):
            self.counter.add("gaps")
        self._intervals.append(dt)

    def poll(self) -> CaptureSample | None:
        """Wait for the library's next frame and take it (the thread's loop body); None when it
        gives no new frame (``empty`` or ``repeated``, see the module docstring)."""
        mc = self.mc  # None once closed
        if mc is None:
            return None
        mc.waitForNextFrame()
        rx = self.now()
        bodies = mc.rigidBodies
        if not bodies:
            self.counter.add("empty")
            return None
        self._arrived(rx)
        rb = bodies.get(self.body)
        if rb is None:
            pose = Spherical(math.nan, math.nan, math.nan, False, "body not in frame")
            self.counter.add("occluded")
        else:
            key = _pose_key(rb)
            if key == self._last_key:
                self.counter.add("repeated")
                return None
            self._last_key = key
            q = rb.rotation
            pose = spherical_of(rb.position, (q.w, q.x, q.y, q.z), self.base, self.r0_m)
            if not pose.ok:
                self.counter.add("implausible")
        self.frames += 1
        self.counter.add("frames")
        self.latest = CaptureSample(self.frames, rx, pose)
        return self.latest

    def counts(self) -> dict[str, Any]:
        """Every count of the module docstring (0 when none) and ``max_interval_s`` [s]."""
        out: dict[str, Any] = {k: self.counter.counts.get(k, 0) for k in COUNTS}
        out["max_interval_s"] = self.max_interval_s
        return out

    @property
    def alive(self) -> bool:
        """The capture thread runs (started and not yet ended)."""
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll()
            except Exception:  # the library's errors (lost server …): counted, never raised
                self.counter.add("library_errors")
                time.sleep(0.01)

    def start(self) -> None:
        """Receive frames in a daemon thread."""
        if self._thread is None and not self._stop.is_set():
            self._thread = threading.Thread(target=self._run, name="mocap", daemon=True)
            self._thread.start()

    def close(self, timeout_s: float = 1.0) -> bool:
        """Stop the thread and release the library's client (its socket closes).

        The thread ends at the library's next return from ``waitForNextFrame()`` (≈10 ms for
        VRPN, a frame period for the others); ``close`` waits up to ``timeout_s`` [s] for it.
        A client blocked on a server that sends nothing cannot be interrupted: the daemon
        thread then ends with the process, and the client is released when its call returns.
        Idempotent; returns whether the thread has ended.
        """
        self._stop.set()
        th = self._thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout_s)
        self.mc = None  # the last reference outside a running call: the client is destroyed
        return not self.alive

    def __enter__(self) -> MocapSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
