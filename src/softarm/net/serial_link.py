"""A serial line carrying protocol v1 datagrams (framing: :mod:`softarm.net.serial_frame`),
with socket-like ends so that the UDP code paths run over it unchanged.

* :class:`SerialLink` owns the port: it reads what has arrived, cuts it into frames, answers
  echo requests at once (the latency self-test), and queues the datagrams by session.
* :class:`SerialChannel` is the stack's end of one session (what a UDP socket ``connect``-ed to
  the board is): ``send``, ``recv`` (``BlockingIOError`` when nothing is queued), ``fileno``
  for ``select``, ``close``. Each backend opens a channel with a fresh random session.
* :class:`SerialServerSocket` is the board's end (what a bound UDP socket is): ``recvfrom``
  gives ``(datagram, session)`` of any session, ``sendto(datagram, session)`` answers it.
* :func:`echo_latency` is the self-test: round trips of echo frames, median and 99th
  percentile [s].

A port is anything with ``read() -> bytes`` (what has arrived, never blocking), ``write(bytes)``,
``fileno()`` and ``close()``: :class:`FdPort` (a file descriptor, e.g. a pseudo-terminal) or
:func:`open_serial` (pyserial, the ``serial`` extra).
"""

from __future__ import annotations

import os
import secrets
import select
import struct
import time
from collections import deque
from typing import Any, Protocol

import numpy as np

from softarm.net import serial_frame as F
from softarm.net.protocol import DropCounter

READ_CHUNK = 4096
ECHO = struct.Struct(">Qd")  # echo id, send time [s, perf_counter]


class Port(Protocol):
    """What :class:`SerialLink` needs of a serial port."""

    def read(self) -> bytes: ...
    def write(self, data: bytes) -> int | None: ...
    def fileno(self) -> int: ...
    def close(self) -> None: ...


class FdPort:
    """A file descriptor as a port (non-blocking; e.g. the master side of a pseudo-terminal)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        os.set_blocking(fd, False)

    def read(self) -> bytes:
        """What has arrived (b"" if nothing)."""
        try:
            return os.read(self.fd, READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return b""

    def write(self, data: bytes) -> int:
        """Write what the line takes now; the rest of a frame is lost (the receiver's CRC drops
        the truncated frame and the next delimiter resynchronises it)."""
        return os.write(self.fd, data)

    def fileno(self) -> int:
        """The descriptor (−1 once closed)."""
        return self.fd

    def close(self) -> None:
        """Close the descriptor."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class _Pyserial:
    def __init__(self, ser: Any) -> None:
        self.ser = ser

    def read(self) -> bytes:
        return bytes(self.ser.read(READ_CHUNK))

    def write(self, data: bytes) -> int | None:
        return int(self.ser.write(data))

    def fileno(self) -> int:
        return int(self.ser.fileno()) if self.ser.is_open else -1

    def close(self) -> None:
        self.ser.close()


def open_serial(port: str, baud: int, write_timeout_s: float = 0.01) -> Port:
    """Open ``port`` at ``baud`` (8N1, raw, no flow control) with pyserial.

    Raises
    ------
    RuntimeError
        If pyserial is not installed (``pip install 'softarm[serial]'``).
    OSError
        If the port cannot be opened (``serial.SerialException`` is an ``OSError``).
    """
    try:
        import serial
    except ImportError:
        raise RuntimeError(
            "the serial link needs pyserial: pip install 'softarm[serial]'"
        ) from None
    ser = serial.Serial(port, baud, timeout=0, write_timeout=write_timeout_s, exclusive=True)
    return _Pyserial(ser)


class SerialLink:
    """One serial line: frames in and out, echo answered, datagrams queued per session.

    Parameters
    ----------
    port : Port
        The line.
    any_session : bool
        The board's end: take datagrams of every session (else only of open channels; others
        are counted ``foreign``).
    """

    def __init__(self, port: Port, any_session: bool = False) -> None:
        self.port = port
        self.counter = DropCounter()
        self.decoder = F.FrameDecoder(self.counter)
        self.any_session = any_session
        self.inbox: deque[tuple[bytes, int]] = deque(maxlen=256)
        self.queues: dict[int, deque[bytes]] = {}
        self.echoes: dict[int, float] = {}  # echo id → receive time [s, perf_counter]

    def fileno(self) -> int:
        """The port's descriptor (for ``select``)."""
        return self.port.fileno()

    def write(self, kind: int, session: int, payload: bytes) -> None:
        """Send one frame (``OSError`` if the line refuses it, e.g. a write time-out)."""
        data = F.encode_frame(kind, session, payload)
        n = self.port.write(data)
        if n is not None and n < len(data):
            self.counter.add("send_partial")

    def pump(self) -> None:
        """Read what has arrived and sort its frames. Never raises: not on the bytes, and not
        on a port that fails (unplugged, peer closed; counted ``port_error``), which then
        simply delivers nothing, so the watchdog sees a silent line."""
        while self.port.fileno() >= 0:
            try:
                data = self.port.read()
            except OSError:
                self.counter.add("port_error")
                return
            if not data:
                return
            for kind, session, payload in self.decoder.feed(data):
                self._on_frame(kind, session, payload)

    def _on_frame(self, kind: int, session: int, payload: bytes) -> None:
        if kind == F.ECHO_REQ:
            try:
                self.write(F.ECHO_REP, session, payload)
            except OSError:
                self.counter.add("send_error")
        elif kind == F.ECHO_REP:
            if len(payload) >= ECHO.size:
                self.echoes[ECHO.unpack_from(payload)[0]] = time.perf_counter()
        elif self.any_session:
            self._enqueue(self.inbox, (payload, session))
        elif session in self.queues:
            self._enqueue(self.queues[session], payload)
        else:
            self.counter.add("foreign")

    def _enqueue(self, q: deque[Any], item: Any) -> None:
        """Append; a full queue drops its oldest datagram, counted ``queue_overflow``."""
        if q.maxlen is not None and len(q) == q.maxlen:
            self.counter.add("queue_overflow")
        q.append(item)

    def channel(self) -> SerialChannel:
        """A new stack session on this line."""
        return SerialChannel(self)

    def close(self) -> None:
        """Close the port."""
        self.port.close()


class SerialChannel:
    """The stack's end of one session: the calls of a connected non-blocking UDP socket."""

    def __init__(self, link: SerialLink) -> None:
        self.link = link
        self.session = secrets.randbelow(2**32)
        while self.session in link.queues:
            self.session = secrets.randbelow(2**32)
        link.queues[self.session] = deque(maxlen=256)
        self.closed = False

    def send(self, data: bytes) -> int:
        """Send one datagram."""
        self.link.write(F.MSG, self.session, data)
        return len(data)

    def recv(self, bufsize: int) -> bytes:
        """The next datagram of this session (``BlockingIOError`` when none has arrived)."""
        self.link.pump()
        q = self.link.queues.get(self.session)
        if not q:
            raise BlockingIOError
        return q.popleft()[:bufsize]

    def fileno(self) -> int:
        """The line's descriptor, −1 once this channel is closed."""
        return -1 if self.closed else self.link.fileno()

    def setblocking(self, flag: bool) -> None:
        """Always non-blocking."""

    def connect(self, address: Any) -> None:
        """Nothing to do: the line has one peer."""

    def close(self) -> None:
        """End the session (the line stays open for the next one)."""
        self.closed = True
        self.link.queues.pop(self.session, None)


class SerialServerSocket:
    """The board's end of the line: the calls of a bound non-blocking UDP socket."""

    def __init__(self, link: SerialLink) -> None:
        link.any_session = True
        self.link = link

    def recvfrom(self, bufsize: int) -> tuple[bytes, int]:
        """``(datagram, session)`` (``BlockingIOError`` when none has arrived)."""
        self.link.pump()
        if not self.link.inbox:
            raise BlockingIOError
        data, session = self.link.inbox.popleft()
        return data[:bufsize], session

    def sendto(self, data: bytes, session: int) -> int:
        """Send one datagram to ``session``."""
        self.link.write(F.MSG, session, data)
        return len(data)

    def fileno(self) -> int:
        """The line's descriptor (−1 once closed)."""
        return self.link.fileno()

    def setblocking(self, flag: bool) -> None:
        """Always non-blocking."""

    def bind(self, address: Any) -> None:
        """Nothing to do."""

    def close(self) -> None:
        """Close the line."""
        self.link.close()


def echo_latency(
    link: SerialLink, count: int = 200, size: int = 64, timeout_s: float = 0.1
) -> dict[str, Any]:
    """Latency self-test: ``count`` echo frames of ``size`` bytes, one at a time.

    Each round trip is timed from the write of the request to the arrival of its reply
    (``time.perf_counter``); a reply later than ``timeout_s`` [s], or a request the line did
    not take (write time-out), counts as lost.

    Returns
    -------
    dict
        ``count``, ``lost``, ``size_bytes`` and ``median_s``, ``p99_s``, ``max_s`` of the round
        trips (NaN if none came back).
    """
    size = max(ECHO.size, min(int(size), F.MAX_PAYLOAD))
    rtts: list[float] = []
    for i in range(count):
        t0 = time.perf_counter()
        try:
            link.write(F.ECHO_REQ, 0, ECHO.pack(i, t0).ljust(size, b"\x55"))
        except OSError:  # the line refused the request (write time-out): lost
            link.counter.add("send_error")
        deadline = t0 + timeout_s
        while i not in link.echoes and time.perf_counter() < deadline:
            select.select([link.fileno()], [], [], max(0.0, deadline - time.perf_counter()))
            link.pump()
        if i in link.echoes:
            rtts.append(link.echoes.pop(i) - t0)
    a = np.asarray(rtts) if rtts else np.array([np.nan])
    return {
        "count": count,
        "lost": count - len(rtts),
        "size_bytes": size,
        "median_s": float(np.median(a)),
        "p99_s": float(np.percentile(a, 99)),
        "max_s": float(np.max(a)),
    }
