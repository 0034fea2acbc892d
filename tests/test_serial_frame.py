"""Serial framing (docs/protocol.md, "Serial link"): COBS and CRC-16 round trips, frames cut
from any split of the byte stream, corrupted and truncated frames dropped and counted, and
thousands of fuzzed byte streams into both ends' decoders without an exception."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.net import protocol as P
from softarm.net import serial_frame as F
from softarm.net.serial_link import SerialLink, SerialServerSocket

GOOD = [
    P.encode(P.Setpoint(7, 0.5, (1.0, 1.1, 1.2), 1)),
    P.encode(P.State(3, 0.0, 1, 5, 0.005, 2, 0.1, (1.0, 1.0, 1.0), -0.4, False, False, 0,
                     (0.1, 0.0, -0.1))),
    P.encode(P.Frame(4, 0.0, 1, 1, 0.004, 0.1, -0.2, True)),
]  # fmt: skip


class BytesPort:
    """A port fed from a list of byte strings (one per read), recording what is written."""

    def __init__(self, chunks: list[bytes] | None = None) -> None:
        self.chunks = list(chunks or [])
        self.written = bytearray()

    def read(self) -> bytes:
        return self.chunks.pop(0) if self.chunks else b""

    def write(self, data: bytes) -> int:
        self.written += data
        return len(data)

    def fileno(self) -> int:
        return 0

    def close(self) -> None:
        pass


def test_crc16_check_value_and_cobs_vectors() -> None:
    assert F.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE check value
    assert F.cobs_encode(b"\x00") == b"\x01\x01"
    assert F.cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert F.cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255)) + b"\x01"


@given(st.binary(max_size=2000))
def test_cobs_round_trip_has_no_zero_and_bounded_overhead(data: bytes) -> None:
    enc = F.cobs_encode(data)
    assert 0 not in enc and len(enc) <= len(data) + len(data) // 254 + 1
    assert F.cobs_decode(enc) == data


@given(st.sampled_from(F.TYPES), st.integers(0, 2**32 - 1), st.binary(max_size=F.MAX_PAYLOAD))
def test_frame_round_trip(kind: int, session: int, payload: bytes) -> None:
    wire = F.encode_frame(kind, session, payload)
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]
    assert len(wire) - 2 <= F.MAX_ENCODED
    assert F.decode_frame(wire[1:-1]) == (kind, session, payload)


@settings(max_examples=200)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=80))
def test_any_split_of_the_stream_gives_the_same_frames(cuts: list[int]) -> None:
    stream = b"".join(F.encode_frame(F.MSG, i, g) for i, g in enumerate(GOOD * 3))
    dec, got, at = F.FrameDecoder(), [], 0
    for c in [*cuts, len(stream)]:
        got += list(dec.feed(stream[at : at + c]))
        at += c
    assert got == [(F.MSG, i, g) for i, g in enumerate(GOOD * 3)]
    assert dec.counter.counts == {}


def test_corrupted_and_truncated_frames_are_dropped_and_counted() -> None:
    """A flipped byte, a truncated frame, a wrong length or type: that frame is dropped under
    its reason and the frames after it arrive intact."""
    rng = np.random.default_rng(5)
    frames = [F.encode_frame(F.MSG, 9, GOOD[i % 3]) for i in range(300)]
    bad = set(rng.choice(300, 60, replace=False).tolist())
    wire = bytearray()
    for i, fr in enumerate(frames):
        b = bytearray(fr)
        if i in bad:
            if i % 2:
                b[int(rng.integers(1, len(b) - 1))] ^= int(rng.integers(1, 256))
            else:
                b = b[: int(rng.integers(2, len(b) - 1))]  # truncated: the next 0x00 ends it
        wire += b
    dec = F.FrameDecoder()
    got = list(dec.feed(bytes(wire)))
    assert [p for _, _, p in got] == [GOOD[i % 3] for i in range(300) if i not in bad]
    assert sum(dec.counter.counts.values()) >= len(bad)
    assert set(dec.counter.counts) <= set(F.FRAME_REASONS)
    body = F.HEADER.pack(F.MSG, 1, 5) + b"abc"  # length says 5, payload has 3
    wrong_len = F.cobs_encode(body + F.crc16(body).to_bytes(2, "big"))
    body = F.HEADER.pack(9, 1, 3) + b"abc"  # unknown type
    wrong_type = F.cobs_encode(body + F.crc16(body).to_bytes(2, "big"))
    dec = F.FrameDecoder()
    assert list(dec.feed(b"\x00" + wrong_len + b"\x00" + wrong_type + b"\x00\x05\x01")) == []
    assert dec.counter.counts == {"frame_length": 1, "frame_type": 1}
    assert list(dec.feed(bytes([7]) * (F.MAX_ENCODED + 10))) == []  # no delimiter: bounded
    assert dec.counter.counts["frame_too_long"] == 1 and len(dec._buf) == 0
    assert list(dec.feed(b"\x11\x00" + F.encode_frame(F.MSG, 2, b"ok"))) == [(F.MSG, 2, b"ok")]


def _fuzz_streams(rng: np.random.Generator, n: int, session: int) -> list[bytes]:
    """Random bytes, random bytes with delimiters, mutated valid frames, and valid frames that
    carry mutated v1 datagrams (these reach protocol.decode)."""
    out = []
    for i in range(n):
        k = i % 4
        if k == 0:
            out.append(rng.bytes(int(rng.integers(0, 1200))))
        elif k == 1:
            a = rng.integers(0, 256, int(rng.integers(0, 1200)), dtype=np.uint8)
            a[rng.random(a.size) < 0.05] = 0
            out.append(a.tobytes())
        elif k == 2:
            b = bytearray(F.encode_frame(F.MSG, session, GOOD[i % 3]))
            for _ in range(int(rng.integers(1, 4))):
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
            out.append(bytes(b))
        else:
            d = bytearray(GOOD[i % 3])
            d[int(rng.integers(len(d)))] ^= int(rng.integers(1, 256))
            out.append(F.encode_frame(F.MSG, session, bytes(d)))
    return out


def test_thousands_of_fuzzed_streams_into_both_decoders_never_raise() -> None:
    """4,000 streams into the stack's end (a channel) and 4,000 into the board's end (server
    socket), each datagram then into protocol.decode: everything is dropped and counted, and a
    valid frame after the garbage still arrives at both ends."""
    stack_port, board_port = BytesPort(), BytesPort()
    ch = SerialLink(stack_port).channel()
    board = SerialServerSocket(SerialLink(board_port))
    last = F.encode_frame(F.MSG, ch.session, GOOD[1])
    counter = P.DropCounter()
    ends = (
        (stack_port, ch.recv, ch.session, 11),
        (board_port, lambda n: board.recvfrom(n)[0], 77, 12),
    )
    for port, end, session, seed in ends:
        got = []
        for stream in [*_fuzz_streams(np.random.default_rng(seed), 4000, session), last]:
            port.chunks = [stream]
            while True:
                try:
                    got.append(end(P.MAX_DATAGRAM + 1))
                except BlockingIOError:
                    break
                counter.receive(got[-1])
        assert got and got[-1] == GOOD[1]
    for link in (ch.link, board.link):
        c = link.counter.counts
        assert set(c) <= set(F.FRAME_REASONS) and sum(c.values()) >= 2000, c
    assert counter.dropped >= 1900 and set(counter.counts) <= {"ok", *P.REASONS}


def test_a_full_session_queue_drops_the_oldest_and_counts_it() -> None:
    """Datagrams nobody reads: the queue keeps the newest 256, each drop counted."""
    port = BytesPort()
    ch = SerialLink(port).channel()
    n = 300
    port.chunks = [
        b"".join(F.encode_frame(F.MSG, ch.session, bytes([k % 256, 1])) for k in range(n))
    ]
    ch.link.pump()
    q = ch.link.queues[ch.session]
    assert ch.link.counter.counts.get("queue_overflow") == n - q.maxlen
    assert q[0] == bytes([(n - q.maxlen) % 256, 1])  # the oldest kept is the first not dropped
