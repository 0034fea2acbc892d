"""Serial framing of protocol v1 (docs/protocol.md, "Serial link"): a byte stream cut into
frames that carry the UDP datagrams unchanged.

One frame on the wire::

    0x00 | COBS( type:u8 | session:u32 | len:u16 | payload[len] | crc:u16 ) | 0x00

* ``0x00`` delimits frames (COBS removes every zero from the frame's body), so a receiver that
  lost bytes resynchronises at the next delimiter. The leading delimiter ends any garbage that
  preceded the frame; an empty frame between two delimiters is skipped, not counted.
* ``type``: :data:`MSG` (payload = one v1 datagram, msgpack map + CRC-32, decoded by
  :func:`softarm.net.protocol.decode` as on UDP), :data:`ECHO_REQ` / :data:`ECHO_REP` (latency
  self-test: the peer sends the payload back unchanged, as an ``ECHO_REP``).
* ``session``: the stack end's session (one per backend, like a UDP source port), so that a
  board tells a new stack session from an old one and the stack ignores replies to another.
* ``len``: payload length in bytes, at most :data:`MAX_PAYLOAD` (the UDP datagram limit).
* ``crc``: CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF, big endian) of
  ``type | session | len | payload``.

Integers are big endian. Every malformed frame is dropped and counted under one of
:data:`FRAME_REASONS` (:class:`FrameDecoder`); decoding never raises on input bytes.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Iterator

from softarm.net.protocol import MAX_DATAGRAM, DropCounter

MSG, ECHO_REQ, ECHO_REP = 0x01, 0x02, 0x03
TYPES = (MSG, ECHO_REQ, ECHO_REP)
MAX_PAYLOAD = MAX_DATAGRAM
HEADER = struct.Struct(">BIH")  # type, session, len
MIN_BODY = HEADER.size + 2
MAX_BODY = HEADER.size + MAX_PAYLOAD + 2
MAX_ENCODED = MAX_BODY + MAX_BODY // 254 + 1  # COBS adds one byte per 254 (and one)
FRAME_REASONS = (
    "frame_too_long", "frame_cobs", "frame_too_short", "frame_crc", "frame_length", "frame_type",
)  # fmt: skip


class FrameError(ValueError):
    """A frame that cannot be decoded; ``reason`` is one of :data:`FRAME_REASONS`."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of ``b"123456789"``: 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` without any zero byte (≤ 1 + n/254 more)."""
    out = bytearray()
    for block in data.split(b"\x00"):
        while len(block) >= 254:
            out += b"\xff" + block[:254]
            block = block[254:]
        out += bytes((len(block) + 1,)) + block
    return bytes(out)


def cobs_decode(enc: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`.

    Raises
    ------
    FrameError
        ``frame_cobs`` if ``enc`` holds a zero or a code byte runs past its end.
    """
    out = bytearray()
    i, n = 0, len(enc)
    while i < n:
        code = enc[i]
        j = i + code
        if code == 0 or j > n:
            raise FrameError("frame_cobs")
        block = enc[i + 1 : j]
        if 0 in block:
            raise FrameError("frame_cobs")
        out += block
        if code < 0xFF and j < n:
            out.append(0)
        i = j
    return bytes(out)


def encode_frame(kind: int, session: int, payload: bytes) -> bytes:
    """The bytes of one frame, delimiters included.

    Raises
    ------
    ValueError
        For an unknown ``kind``, a session outside [0, 2³²) or a payload over
        :data:`MAX_PAYLOAD` bytes.
    """
    if kind not in TYPES or not 0 <= session < 2**32 or len(payload) > MAX_PAYLOAD:
        raise ValueError(f"frame: type {kind}, session {session}, {len(payload)} bytes")
    body = HEADER.pack(kind, session, len(payload)) + payload
    return b"\x00" + cobs_encode(body + struct.pack(">H", crc16(body))) + b"\x00"


def decode_frame(enc: bytes) -> tuple[int, int, bytes]:
    """``(type, session, payload)`` of one COBS-encoded frame (delimiters removed).

    Raises
    ------
    FrameError
        For a frame that is too long, not COBS, too short, has a bad CRC, a length that does
        not match, or an unknown type.
    """
    if len(enc) > MAX_ENCODED:
        raise FrameError("frame_too_long")
    body = cobs_decode(enc)
    if len(body) < MIN_BODY:
        raise FrameError("frame_too_short")
    if crc16(body[:-2]) != struct.unpack(">H", body[-2:])[0]:
        raise FrameError("frame_crc")
    kind, session, length = HEADER.unpack_from(body)
    if length != len(body) - MIN_BODY:
        raise FrameError("frame_length")
    if kind not in TYPES:
        raise FrameError("frame_type")
    return kind, session, body[HEADER.size : -2]


class FrameDecoder:
    """Cuts a byte stream into frames: :meth:`feed` any bytes, get the valid frames out.

    Bad frames are counted in ``counter`` under their reason; bytes beyond
    :data:`MAX_ENCODED` without a delimiter are discarded up to the next one
    (``frame_too_long``), so memory stays bounded whatever arrives.
    """

    def __init__(self, counter: DropCounter | None = None) -> None:
        self.counter = counter or DropCounter()
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> Iterator[tuple[int, int, bytes]]:
        """Add ``data``; yield ``(type, session, payload)`` of each frame it completes."""
        *done, rest = (bytes(self._buf) + data).split(b"\x00")
        for i, enc in enumerate(done):
            if i == 0 and self._overflow:
                self._overflow = False  # the end of a frame already counted too long
                continue
            if not enc:
                continue
            try:
                yield decode_frame(enc)
            except FrameError as exc:
                self.counter.add(exc.reason)
        if done:
            self._overflow = False
        if len(rest) > MAX_ENCODED:
            if not self._overflow:
                self.counter.add("frame_too_long")
            self._overflow, rest = True, b""
        self._buf = bytearray(rest)
