"""Wire protocol v1 between the stack and a valve board / motion-capture peer (docs/protocol.md).

One UDP datagram is one message: a msgpack map followed by the CRC-32 (big endian, 4 bytes) of
the map's bytes. Datagrams longer than :data:`MAX_DATAGRAM` bytes, with a bad CRC, an unknown
version or type, a missing or ill-typed field, or a non-finite number where one is required are
rejected by :func:`decode` with a :class:`ProtocolError` whose ``reason`` is one of
:data:`REASONS`; receivers drop such packets and count them (:class:`DropCounter`), never crash.

Messages (``t`` field): ``sp`` setpoint and ``rs`` reset (stack → board), ``st`` state (board →
stack, every board chunk, 200 Hz by default), ``mc`` motion-capture frame (capture → stack, at
the capture rate). All times are seconds on the sender's monotonic clock (board time: since the
last reset).
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import asdict, dataclass, field
from typing import Any

import msgpack

VERSION = 1
MAX_DATAGRAM = 512  # bytes, CRC included
MAX_SEQ = 2**63 - 1
MAX_PRESSURE_FIELD_BAR = 50.0  # plausibility bound of pressure fields (the board clamps again)
REASONS = ("too_long", "too_short", "crc", "msgpack", "not_a_map", "version", "type", "field")


class ProtocolError(ValueError):
    """A datagram that is not a valid v1 message; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Setpoint:
    """Stack → board: three bellows setpoints [bar gauge] and the vacuum command (0 off, 1 on,
    2 eject); ``seq`` strictly increases per stack session, ``ts`` is the send time [s]."""

    seq: int
    ts: float
    p: tuple[float, float, float]
    vac: int


@dataclass(frozen=True)
class Reset:
    """Stack → board: rest at ``p`` [bar] for ``settle`` [s], restart the board clock at tick 0.

    ``trial`` numbers the trial (disturbances of a simulated board), ``new`` marks the first
    reset of a stack session (a simulated board builds a fresh arm), ``keep`` carries the slow
    (viscoelastic) state over from the previous trial, ``load`` [kg] and ``obj`` describe the
    scene a simulated board builds (a hardware board checks them against its own)."""

    seq: int
    ts: float
    p: tuple[float, float, float]
    settle: float
    trial: int
    new: bool
    keep: bool
    load: float
    obj: bool


@dataclass(frozen=True)
class State:
    """Board → stack, once per board chunk (default 5 ms).

    ``rst`` is the seq of the reset this board session follows; ``tick`` the board's inner tick
    and ``bt`` its time [s] since that reset; ``ack``/``ack_ts`` the seq and send time of the
    newest setpoint applied (−1/0.0 before the first); ``p`` bellows pressures [bar gauge],
    ``pv`` cup pressure [bar gauge]; ``trip`` over-pressure vent (latched), ``vent`` heartbeat
    vent (latched until the next reset); ``sat`` saturated inner ticks and ``u`` mean valve
    commands over the last outer period."""

    seq: int
    ts: float
    rst: int
    tick: int
    bt: float
    ack: int
    ack_ts: float
    p: tuple[float, float, float]
    pv: float
    trip: bool
    vent: bool
    sat: int
    u: tuple[float, float, float]


@dataclass(frozen=True)
class Frame:
    """Capture → stack: frame number ``frame``, capture time ``cap`` [s, board clock], joint
    angles ``a``, ``b`` [rad] (NaN allowed only when ``ok`` is False) and radius ``r`` [m]."""

    seq: int
    ts: float
    rst: int
    frame: int
    cap: float
    a: float
    b: float
    ok: bool
    r: float = field(default=math.nan)


Message = Setpoint | Reset | State | Frame
_TYPES: dict[str, type[Any]] = {"sp": Setpoint, "rs": Reset, "st": State, "mc": Frame}
_TAGS = {cls: tag for tag, cls in _TYPES.items()}


def encode(msg: Message) -> bytes:
    """The datagram of ``msg``: msgpack map ``{v, t, fields…}`` plus its CRC-32.

    Raises
    ------
    ValueError
        If the encoded datagram exceeds :data:`MAX_DATAGRAM` bytes.
    """
    body = msgpack.packb({"v": VERSION, "t": _TAGS[type(msg)], **asdict(msg)}, use_bin_type=True)
    out: bytes = body + struct.pack(">I", zlib.crc32(body))
    if len(out) > MAX_DATAGRAM:
        raise ValueError(f"message of {len(out)} bytes exceeds MAX_DATAGRAM={MAX_DATAGRAM}")
    return out


def _body(data: bytes) -> dict[Any, Any]:
    if len(data) > MAX_DATAGRAM:
        raise ProtocolError("too_long", f"{len(data)} bytes")
    if len(data) < 5:
        raise ProtocolError("too_short", f"{len(data)} bytes")
    body, (crc,) = data[:-4], struct.unpack(">I", data[-4:])
    if zlib.crc32(body) != crc:
        raise ProtocolError("crc")
    try:
        obj = msgpack.unpackb(
            body,
            raw=False,
            strict_map_key=True,
            max_str_len=16,
            max_bin_len=0,
            max_array_len=3,
            max_map_len=16,
            max_ext_len=0,
        )
    except Exception as exc:  # msgpack raises several types (ExtraData, ValueError, …)
        raise ProtocolError("msgpack", type(exc).__name__) from None
    if not isinstance(obj, dict):
        raise ProtocolError("not_a_map", type(obj).__name__)
    return obj


def _num(
    name: str, v: Any, finite: bool = True, lo: float = -math.inf, hi: float = math.inf
) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ProtocolError("field", f"{name} must be a number")
    x = float(v)
    if math.isnan(x) and not finite:
        return x
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ProtocolError("field", f"{name}={v!r} must be finite in [{lo}, {hi}]")
    return x


def _int(name: str, v: Any, lo: int, hi: int = MAX_SEQ) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ProtocolError("field", f"{name} must be an integer in [{lo}, {hi}]")
    return v


def _bool(name: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ProtocolError("field", f"{name} must be a boolean")
    return v


def _vec3(name: str, v: Any, lo: float, hi: float) -> tuple[float, float, float]:
    if not isinstance(v, list | tuple) or len(v) != 3:
        raise ProtocolError("field", f"{name} must be an array of 3 numbers")
    a, b, c = (_num(f"{name}[{i}]", x, lo=lo, hi=hi) for i, x in enumerate(v))
    return (a, b, c)


_P = MAX_PRESSURE_FIELD_BAR
_RULES: dict[str, Any] = {
    "seq": lambda v: _int("seq", v, 0),
    "ts": lambda v: _num("ts", v),
    "rst": lambda v: _int("rst", v, -1),
    "p": lambda v: _vec3("p", v, -1.0, _P),
    "vac": lambda v: _int("vac", v, 0, 2),
    "settle": lambda v: _num("settle", v, lo=0.0, hi=60.0),
    "trial": lambda v: _int("trial", v, 0, 2**31),
    "new": lambda v: _bool("new", v),
    "keep": lambda v: _bool("keep", v),
    "load": lambda v: _num("load", v, lo=0.0, hi=5.0),
    "obj": lambda v: _bool("obj", v),
    "tick": lambda v: _int("tick", v, 0),
    "bt": lambda v: _num("bt", v, lo=0.0),
    "ack": lambda v: _int("ack", v, -1),
    "ack_ts": lambda v: _num("ack_ts", v),
    "pv": lambda v: _num("pv", v, lo=-1.5, hi=_P),
    "trip": lambda v: _bool("trip", v),
    "vent": lambda v: _bool("vent", v),
    "sat": lambda v: _int("sat", v, 0, 10**6),
    "u": lambda v: _vec3("u", v, -1.0, 1.0),
    "frame": lambda v: _int("frame", v, -1),
    "cap": lambda v: _num("cap", v),
    "a": lambda v: _num("a", v, finite=False, lo=-math.pi, hi=math.pi),
    "b": lambda v: _num("b", v, finite=False, lo=-math.pi, hi=math.pi),
    "ok": lambda v: _bool("ok", v),
    "r": lambda v: _num("r", v, finite=False, lo=0.0, hi=10.0),
}


def decode(data: bytes) -> Message:
    """Parse and validate one datagram.

    Raises
    ------
    ProtocolError
        For anything that is not a valid v1 message (see module docstring).
    """
    obj = _body(data)
    if obj.get("v") != VERSION or isinstance(obj.get("v"), bool):
        raise ProtocolError("version", repr(obj.get("v"))[:20])
    kind = obj.get("t")
    cls = _TYPES.get(kind) if isinstance(kind, str) else None  # a list or map is no type name
    if cls is None:
        raise ProtocolError("type", repr(obj.get("t"))[:20])
    names = [f for f in cls.__dataclass_fields__ if f in obj or f != "r"]
    if set(obj) - {"v", "t", *cls.__dataclass_fields__}:
        raise ProtocolError("field", "unknown key")
    try:
        values = {n: _RULES[n](obj[n]) for n in names}
    except KeyError as exc:
        raise ProtocolError("field", f"missing {exc.args[0]}") from None
    msg: Message = cls(**values)
    if isinstance(msg, Frame) and msg.ok and not (math.isfinite(msg.a) and math.isfinite(msg.b)):
        raise ProtocolError("field", "a valid frame needs finite angles")
    return msg


@dataclass
class DropCounter:
    """Counts of received datagrams by outcome (``ok`` or a reason of :data:`REASONS`, plus
    ``stale`` / ``duplicate`` / ``foreign`` for valid messages a receiver chose to ignore)."""

    counts: dict[str, int] = field(default_factory=dict)

    def add(self, key: str) -> None:
        """Count one datagram under ``key``."""
        self.counts[key] = self.counts.get(key, 0) + 1

    def receive(self, data: bytes) -> Message | None:
        """Decode ``data``; a bad datagram is counted under its reason and gives None."""
        try:
            msg = decode(data)
        except ProtocolError as exc:
            self.add(exc.reason)
            return None
        self.add("ok")
        return msg

    @property
    def dropped(self) -> int:
        """Datagrams rejected by :func:`decode`."""
        return sum(v for k, v in self.counts.items() if k in REASONS)
