"""``--backend mocap``: the valve board on the UDP link, the angles from a real motion-capture
system through libmotioncapture (the ``mocap`` extra, PyPI ``motioncapture``: Vicon,
OptiTrack, Qualisys, VRPN, Nokov, …) instead of the board's ``mc`` stream (control side).

:class:`MocapSource` runs the library's blocking ``waitForNextFrame()`` in a daemon thread and
keeps the newest :class:`CaptureSample` of one rigid body: a frame number counted here (the
library reports none), the receive time minus the stated ``latency_s`` as capture time, and
(α, β, R) from :func:`softarm.backends.mocap_pose.spherical_of`. Our body missing from a frame
that has others (occluded) or an implausible pose gives an invalid sample; a frame without
any body is no frame. :class:`MocapNetBackend` is a
:class:`~softarm.backends.net.NetBackend` whose measurement takes its capture fields from the
source; the board's own frames are ignored. A source that stops delivering leaves the frame
number still, which the supervisor treats as a stale stream (degraded, then a stop; R4).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from softarm.backends.base import Measurement
from softarm.backends.mocap_pose import BaseFrame, Spherical, spherical_of
from softarm.backends.net import NetBackend, NetCell
from softarm.backends.options import split_options
from softarm.net.config import Net
from softarm.timing import Clock


@dataclass(frozen=True)
class CaptureSample:
    """One frame of the tracked body: number, receive time [s, ``time.perf_counter``], pose."""

    frame: int
    rx_s: float
    pose: Spherical


class MocapOptions(BaseModel):
    """``--backend-option`` fields of the capture system (``base.*``: the calibration)."""

    model_config = ConfigDict(frozen=True, extra="forbid", coerce_numbers_to_str=True)

    system: str = Field(min_length=1, max_length=40, description="libmotioncapture type")
    hostname: str = Field("127.0.0.1", min_length=1, max_length=253, description="server")
    body: str = Field(min_length=1, max_length=200, description="rigid body name")
    latency_s: float = Field(0.0, ge=0, le=0.5, description="capture → delivery latency [s]")
    connect_timeout_s: float = Field(5.0, gt=0, le=120, description="give up connecting [s]")
    library_options: dict[str, str] = Field(
        default_factory=dict, description="more settings of the library's client"
    )
    base: BaseFrame = BaseFrame()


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


class MocapSource:
    """The newest pose of one rigid body from a libmotioncapture object.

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
    """

    def __init__(self, mc: Any, body: str, base: BaseFrame, r0_m: float) -> None:
        self.mc, self.body, self.base, self.r0_m = mc, body, base, r0_m
        self.latest: CaptureSample | None = None
        self.frames = 0
        self.invalid = 0
        self.empty = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def poll(self) -> CaptureSample | None:
        """Wait for the library's next frame and take it (the thread's loop body).

        A frame without any rigid body is no frame (None; counted ``empty``): libmotioncapture's
        VRPN client polls at a fixed rate and reports nothing between updates, and its Vicon
        client leaves occluded bodies out. The frame number then stays, so a stream that
        delivers nothing is stale to the supervisor. A frame with other bodies but not ours
        (ours occluded) is an invalid sample.
        """
        self.mc.waitForNextFrame()
        rx = time.perf_counter()
        bodies = self.mc.rigidBodies
        if not bodies:
            self.empty += 1
            return None
        rb = bodies.get(self.body)
        if rb is None:
            pose = Spherical(math.nan, math.nan, math.nan, False, "body not in frame")
        else:
            q = rb.rotation
            pose = spherical_of(rb.position, (q.w, q.x, q.y, q.z), self.base, self.r0_m)
        self.frames += 1
        self.invalid += not pose.ok
        self.latest = CaptureSample(self.frames, rx, pose)
        return self.latest

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll()
            except Exception:  # the library's errors (lost server …): counted, never raised
                self.errors += 1
                time.sleep(0.01)

    def start(self) -> None:
        """Receive frames in a daemon thread (the library call blocks, so it cannot be joined
        while no frame comes; :meth:`stop` ends it at its next frame)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="mocap", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop taking frames."""
        self._stop.set()


class MocapNetBackend(NetBackend):
    """A :class:`NetBackend` whose angles come from a :class:`MocapSource`."""

    def __init__(self, source: MocapSource, latency_s: float, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.source, self.latency_s = source, latency_s

    def _measurement(self) -> Measurement:
        m = super()._measurement()
        s = self.source.latest
        if s is None:
            return dataclasses.replace(
                m, frame=-1, capture_time_s=-math.inf, alpha_rad=math.nan, beta_rad=math.nan,
                valid=False,
            )  # fmt: skip
        ok = s.pose.ok
        return dataclasses.replace(
            m, frame=s.frame, capture_time_s=s.rx_s - self.latency_s - self._t0,
            alpha_rad=s.pose.alpha_rad if ok else math.nan,
            beta_rad=s.pose.beta_rad if ok else math.nan, valid=ok,
        )  # fmt: skip


class MocapCell(NetCell):
    """Backends on the UDP board, angles from one shared capture source."""

    kind = "mocap"

    def __init__(self, source: MocapSource, latency_s: float, net: Net, clock: Clock) -> None:
        super().__init__(net, clock)
        self.source, self.latency_s = source, latency_s

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> MocapNetBackend:
        """A new link session reading the shared source."""
        b = MocapNetBackend(self.source, self.latency_s, self.net, self.clock, load_kg, with_object)
        self.backends.append(b)
        return b


def mocap_cell(
    cfg: Any, seed: int = 0, connect: Callable[..., Any] = library_connect, **options: Any
) -> MocapCell:
    """The ``--backend mocap`` factory: ``system``, ``hostname``, ``body``, ``latency_s``,
    ``connect_timeout_s``, ``library_options.*`` (passed on to ``motioncapture.connect``, e.g.
    ``port`` or ``interface_ip``, or ``rigid_bodies`` of its ``mock`` type), ``base.*`` and
    ``net`` fields as options; ``connect(system, hostname, timeout_s, library_options)`` opens
    the library (tests may pass a fake with the library's API).

    Raises
    ------
    ValueError
        A missing or unknown option, a value out of range, or a capture system that cannot be
        reached, naming it.
    """
    opts, net = split_options(MocapOptions, cfg, options, "mocap")
    try:
        mc = connect(opts.system, opts.hostname, opts.connect_timeout_s, opts.library_options)
    except RuntimeError as exc:
        raise ValueError(f"mocap option system={opts.system}: {exc}") from None
    source = MocapSource(mc, opts.body, opts.base, cfg.arm.radius_m)
    source.start()
    clock = Clock(cfg.timing.inner_rate_hz, cfg.timing.outer_rate_hz)
    return MocapCell(source, opts.latency_s, net, clock)
