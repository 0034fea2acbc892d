"""Wire protocol v1: round trips, limits, and thousands of malformed datagrams on both ends."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import time
import zlib

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softarm.backends.base import Command
from softarm.net import protocol as P
from tests.net_support import free_socket, served_board, supervised_run

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime

fin = st.floats(-1e6, 1e6, allow_nan=False)
pres = st.floats(-1.0, P.MAX_PRESSURE_FIELD_BAR)
vec3 = st.tuples(pres, pres, pres)
seq = st.integers(0, P.MAX_SEQ)
ang = st.floats(-math.pi, math.pi)
unit3 = st.tuples(*[st.floats(-1.0, 1.0)] * 3)

messages = st.one_of(
    st.builds(P.Setpoint, seq, fin, vec3, st.integers(0, 2)),
    st.builds(
        P.Reset, seq, fin, vec3, st.floats(0, 60), st.integers(0, 2**31), st.booleans(),
        st.booleans(), st.floats(0, 5), st.booleans(),
    ),
    st.builds(
        P.State, seq, fin, st.integers(-1, P.MAX_SEQ), st.integers(0, P.MAX_SEQ),
        st.floats(0, 1e6), st.integers(-1, P.MAX_SEQ), fin, vec3, st.floats(-1.5, 50),
        st.booleans(), st.booleans(), st.integers(0, 10**6), unit3,
    ),
    st.builds(
        P.Frame, seq, fin, st.integers(-1, P.MAX_SEQ), st.integers(-1, P.MAX_SEQ), fin, ang,
        ang, st.just(True), st.floats(0, 10),
    ),
)  # fmt: skip


@given(messages)
def test_round_trip_within_the_size_limit(msg: P.Message) -> None:
    data = P.encode(msg)
    assert len(data) <= P.MAX_DATAGRAM
    assert P.decode(data) == msg


def _crc(body: bytes) -> bytes:
    return body + struct.pack(">I", zlib.crc32(body))


def test_each_rejection_reason_is_named() -> None:
    good = P.encode(P.Setpoint(1, 0.0, (1.0, 1.0, 1.0), 0))
    cases = {
        "too_long": b"x" * (P.MAX_DATAGRAM + 1),
        "too_short": b"abc",
        "crc": good[:-1] + bytes([good[-1] ^ 1]),
        "msgpack": _crc(b"\xc1"),
        "not_a_map": _crc(msgpack.packb([1, 2])),
        "version": _crc(msgpack.packb({"v": 2, "t": "sp"})),
        "type": _crc(msgpack.packb({"v": 1, "t": "xx"})),
        "field": _crc(msgpack.packb({"v": 1, "t": "sp", "seq": 1, "ts": 0.0, "p": [1, 1, 1]})),
    }
    for reason, data in cases.items():
        with pytest.raises(P.ProtocolError) as exc:
            P.decode(data)
        assert exc.value.reason == reason
    # found by the mutation fuzz below: an unhashable type field raised TypeError
    with pytest.raises(P.ProtocolError) as exc:
        P.decode(_crc(msgpack.packb({"v": 1, "t": [1, 2]})))
    assert exc.value.reason == "type"
    nan_sp = {"v": 1, "t": "sp", "seq": 1, "ts": 0.0, "p": [1.0, math.nan, 1.0], "vac": 0}
    with pytest.raises(P.ProtocolError, match="p\\[1\\]"):
        P.decode(_crc(msgpack.packb(nan_sp)))
    valid_nan = {"v": 1, "t": "mc", "seq": 1, "ts": 0.0, "rst": 1, "frame": 3, "cap": 0.1}
    with pytest.raises(P.ProtocolError, match="finite angles"):
        P.decode(_crc(msgpack.packb({**valid_nan, "a": math.nan, "b": 0.0, "ok": True})))


json_like = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=20),
    lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=8), c, max_size=16),
    max_leaves=8,
)


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=600), json_like.map(lambda o: _crc(msgpack.packb(o)))))
def test_random_datagrams_are_dropped_and_counted(data: bytes) -> None:
    counter = P.DropCounter()
    msg = counter.receive(data)
    assert (msg is None) == (counter.dropped == 1)


@settings(max_examples=800)
@given(messages, st.integers(0, 10**6), st.integers(1, 255))
def test_mutated_valid_messages_never_raise_anything_else(msg: P.Message, at: int, x: int) -> None:
    body = bytearray(P.encode(msg)[:-4])
    body[at % len(body)] ^= x
    counter = P.DropCounter()
    counter.receive(_crc(bytes(body)))  # decodes or is dropped with a reason, never raises
    assert sum(counter.counts.values()) == 1


def _garbage(rng: np.random.Generator, n: int) -> list[bytes]:
    good = [
        P.encode(P.Setpoint(10**6, 0.0, (1.0, 1.0, 1.0), 1)),
        P.encode(P.Reset(10**6, 0.0, (0.5, 0.5, 0.5), 0.0, 0, False, True, 0.0, False)),
        P.encode(P.State(1, 0.0, 1, 0, 0.0, -1, 0.0, (1.0, 1.0, 1.0), 0.0, False, False, 0,
                         (0.0, 0.0, 0.0))),
    ]  # fmt: skip
    out = []
    for i in range(n):
        if i % 3 == 0:
            out.append(rng.bytes(int(rng.integers(0, 600))))
        else:
            body = bytearray(good[i % len(good)][:-4])
            body[int(rng.integers(len(body)))] = int(rng.integers(256))
            out.append(_crc(bytes(body)) if i % 3 == 1 else bytes(body) + b"\0\0\0\0")
    return out


def test_thousands_of_fuzzed_packets_on_the_board_end() -> None:
    """3,000 malformed datagrams at a serving board: it keeps serving and counts them."""
    with served_board() as s:
        tx = free_socket()
        for i, data in enumerate(_garbage(np.random.default_rng(1), 3000)):
            tx.sendto(data, ("127.0.0.1", s.cfg.net.port))
            if i % 100 == 99:
                time.sleep(0.01)  # let the board drain its socket buffer
        time.sleep(0.2)
        counts = dict(s.board.counter.counts)
        assert sum(counts.values()) >= 2000  # a few may be lost in the socket buffer
        assert sum(v for k, v in counts.items() if k in P.REASONS) >= 1500
        log, _ = supervised_run(s.cfg, 10)  # and it still serves a run afterwards
        assert not log.stopped
        tx.close()


def test_thousands_of_fuzzed_packets_on_the_stack_end() -> None:
    """A NetBackend flooded with 3,000 malformed datagrams from its peer drops and counts them."""
    from softarm.backends.net import NetBackend
    from softarm.simconfig import load_config
    from softarm.timing import Clock

    peer = free_socket()
    cfg = load_config(overrides=[f"net.port={peer.getsockname()[1]}"])
    nb = NetBackend(cfg.net, Clock())
    nb.send(Command(np.zeros(3)))
    _, addr = peer.recvfrom(600)
    for i, data in enumerate(_garbage(np.random.default_rng(2), 3000)):
        peer.sendto(data, addr)
        if i % 100 == 99:
            nb._wait(time.perf_counter() + 0.001)
    nb._wait(time.perf_counter() + 0.1)
    assert sum(nb.counter.counts.values()) >= 2000
    assert "ok" not in nb.counter.counts or nb.counter.counts.get("foreign", 0) >= 1
    nb.close()
    peer.close()


def test_stack_side_imports_nothing_of_the_twin() -> None:
    code = (
        "import sys, softarm.backends.net, softarm.runner, softarm.realtime;"
        "bad=[m for m in sys.modules if m.startswith(('softarm.twin','softarm.sim'))];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
