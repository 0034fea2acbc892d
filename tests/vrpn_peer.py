"""A minimal VRPN tracker server (the simulated capture peer of the mocap tests).

It speaks as much of VRPN's TCP protocol (vrpn_Connection.C, version 07) as a
``vrpn_Tracker_Remote`` needs: the 24-byte cookie exchange, one sender description (the rigid
body's name), one type description (``vrpn_Tracker Pos_Quat``), then pose messages at a fixed
rate. A message is a header of five big-endian int32 (length of header plus payload, time in
s and µs, sender id, type id) padded to 24 bytes, and a payload padded to a multiple of 8. A pose
payload is int32 sensor, int32 padding, three float64 positions [m] and a float64 quaternion
(x, y, z, w), all big endian. Clients connect with the host name ``tcp://127.0.0.1:PORT``.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Callable

MAGIC = b"vrpn: ver. 07.38"
COOKIE = (MAGIC + b"  0").ljust(24, b"\0")
SENDER_DESCRIPTION, TYPE_DESCRIPTION = -1, -2
POS_QUAT = "vrpn_Tracker Pos_Quat"

Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]  # p, (w, x, y, z)


def _message(sender: int, kind: int, payload: bytes) -> bytes:
    t = time.time()
    header = struct.pack(">IIIiiI", 24 + len(payload), int(t), int((t % 1) * 1e6), sender, kind, 0)
    return header + payload + b"\0" * (-len(payload) % 8)


def _name(name: str) -> bytes:
    raw = name.encode() + b"\0"
    return struct.pack(">I", len(raw)) + raw


class VrpnTracker:
    """Serves one tracker ``name`` whose pose is ``pose(t)`` (t [s] since the client connected),
    or None for a frame without it, at ``rate_hz``, to one client at a time, in a thread."""

    def __init__(self, name: str, pose: Callable[[float], Pose | None], rate_hz: float) -> None:
        self.name, self.pose, self.dt = name, pose, 1.0 / rate_hz
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.sent = 0
        self.stop = threading.Event()
        self.disconnected = threading.Event()  # the client closed its connection
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    @property
    def hostname(self) -> str:
        """What libmotioncapture's ``vrpn`` type takes as ``hostname``."""
        return f"tcp://127.0.0.1:{self.port}"

    def _serve(self) -> None:
        self.sock.settimeout(0.2)
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            try:
                self._stream(conn)
            except OSError:
                pass
            finally:
                conn.close()

    def _stream(self, conn: socket.socket) -> None:
        conn.sendall(COOKIE)
        conn.settimeout(5.0)
        got = b""
        while len(got) < 24:
            got += conn.recv(24 - len(got))
        if not got.startswith(MAGIC[:12]):
            return
        conn.sendall(
            _message(0, SENDER_DESCRIPTION, _name(self.name))
            + _message(0, TYPE_DESCRIPTION, _name(POS_QUAT))
        )
        conn.setblocking(False)
        t0 = time.perf_counter()
        k = 0
        while not self.stop.is_set():
            k += 1
            time.sleep(max(0.0, t0 + k * self.dt - time.perf_counter()))
            try:
                if conn.recv(65536) == b"":  # the client's descriptions: read and ignored
                    self.disconnected.set()  # ... or the end of the connection
                    return
            except BlockingIOError:
                pass
            pose = self.pose(k * self.dt)
            if pose is None:
                continue
            (x, y, z), (qw, qx, qy, qz) = pose
            body = struct.pack(">ii3d4d", 0, 0, x, y, z, qx, qy, qz, qw)
            conn.sendall(_message(0, 0, body))
            self.sent += 1

    def close(self) -> None:
        """Stop serving."""
        self.stop.set()
        self.thread.join(timeout=2)
        self.sock.close()
