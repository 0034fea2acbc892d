"""``--backend mocap``: the valve board on the UDP link, the angles from a real motion-capture
system through libmotioncapture (the ``mocap`` extra, PyPI ``motioncapture``: Vicon,
OptiTrack, Qualisys, VRPN, Nokov, …) instead of the board's ``mc`` stream (control side).

:class:`~softarm.backends.mocap_source.MocapSource` keeps the newest pose of one rigid body in a
thread and counts what it could not use (occluded, implausible, empty, repeated frames, library
errors, arrival gaps). :class:`MocapNetBackend` is a :class:`~softarm.backends.net.NetBackend`
whose measurement takes its capture fields from the source: the frame number, the receive time
minus the stated ``latency_s`` as capture time [s], α, β [rad] and the radius R [m]
(``Measurement.radius_m``); an invalid sample has NaN in all three. The board's own frames are
ignored. A source that stops delivering, or delivers the same pose bit for bit (a stalled
tracker), leaves the frame number still, which the supervisor treats as a stale stream
(degraded, then a protective stop ``hold_time_s`` after the last new pose; R4).

:class:`MocapCell` owns the source: :meth:`MocapCell.close` (also as a context manager, and
called by the command line on every exit path) closes its link sessions (vent) and then the
source (thread stopped, the library's client released).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from softarm.backends.base import Measurement
from softarm.backends.mocap_pose import BaseFrame
from softarm.backends.mocap_source import CaptureSample, MocapSource, library_connect
from softarm.backends.net import NetBackend, NetCell
from softarm.backends.options import split_options
from softarm.net.config import Net
from softarm.timing import Clock

__all__ = [
    "CaptureSample", "MocapCell", "MocapNetBackend", "MocapOptions", "MocapSource",
    "library_connect", "mocap_cell",
]  # fmt: skip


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


class MocapNetBackend(NetBackend):
    """A :class:`NetBackend` whose angles and radius come from a :class:`MocapSource`."""

    def __init__(self, source: MocapSource, latency_s: float, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.source, self.latency_s = source, latency_s

    def _measurement(self) -> Measurement:
        m = super()._measurement()
        s = self.source.latest
        if s is None:
            return dataclasses.replace(
                m, frame=-1, capture_time_s=-math.inf, alpha_rad=math.nan, beta_rad=math.nan,
                valid=False, radius_m=math.nan,
            )  # fmt: skip
        ok = s.pose.ok
        return dataclasses.replace(
            m, frame=s.frame, capture_time_s=s.rx_s - self.latency_s - self._t0,
            alpha_rad=s.pose.alpha_rad if ok else math.nan,
            beta_rad=s.pose.beta_rad if ok else math.nan, valid=ok,
            radius_m=s.pose.radius_m if ok else math.nan,
        )  # fmt: skip


class MocapCell(NetCell):
    """Backends on the UDP board, angles from one shared capture source (closed with it)."""

    kind = "mocap"

    def __init__(self, source: MocapSource, latency_s: float, net: Net, clock: Clock) -> None:
        super().__init__(net, clock)
        self.source, self.latency_s = source, latency_s

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> MocapNetBackend:
        """A new link session reading the shared source."""
        b = MocapNetBackend(self.source, self.latency_s, self.net, self.clock, load_kg, with_object)
        self.backends.append(b)
        return b

    def close(self) -> None:
        """Close every link session (zero setpoints: vent), then the capture source (its
        thread stopped, the library's client and its socket released). Idempotent."""
        super().close()
        self.source.close()

    def realtime_report(self) -> dict[str, Any]:
        """The link's timing and counts (:meth:`NetCell.realtime_report`) and the capture
        counts under ``capture`` (:meth:`MocapSource.counts`)."""
        return {**super().realtime_report(), "capture": self.source.counts()}

    def summary(self) -> str:
        """One line for the end of a command: the capture counts."""
        c = self.source.counts()
        state = "still blocked in the library" if self.source.alive else "stopped"
        return (
            f"mocap: {c['frames']} frames ({c['occluded']} occluded, {c['implausible']} "
            f"implausible), {c['repeated']} repeated, {c['empty']} empty, "
            f"{c['library_errors']} library errors, {c['gaps']} gaps (longest "
            f"{c['max_interval_s'] * 1e3:.0f} ms); capture thread {state}"
        )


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
