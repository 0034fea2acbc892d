r"""Per-step timing of a real-time run over the link (control side: nothing here imports the
twin).

:class:`LinkSteps` keeps one row per 50 Hz step in a preallocated array (filled by
:class:`softarm.backends.net.NetBackend` with a few float stores per datagram, no allocation
on the hot path; it doubles, between steps, only if a run outgrows it). The real-time runner
copies the rows into the run log as ``info/link_*`` columns beside ``info/rt_*``, so they are
in every signals file of the run (HDF5, and MCAP with ``--mcap``).

Row :math:`n` describes step :math:`n`: the measurement its policy saw (taken at the step's
release) and the setpoint it sent. Times [s] are on the stack's clock, whose origin is the
arrival of the reset's acknowledgement (the board's tick 0, up to the one-way latency); the
board's tick :math:`k` starts at :math:`k\,h` on it (:math:`h` = 1 ms at 1 kHz).

``link_state_tick``
    Board tick of the state the measurement came from (nominal: ``ratio`` · n, 20 n).
``link_state_age_s``
    Measurement time − arrival of that state.
``link_frame``, ``link_frame_age_s``
    Capture frame number used (−1: none yet) and measurement time − its capture time
    (capture latency plus the wait for the step's release).
``link_frame_advance``
    Frame number − the previous step's (nominal: capture rate / 50 Hz = 4); 0: the frame was
    held (the same frame as the step before), NaN at step 0.
``link_frames_rx``, ``link_states_rx``, ``link_dropped``
    Frames and states accepted, and datagrams dropped (malformed, stale, duplicate, foreign),
    since the previous measurement (nominal 4, 4, 0).
``link_send_s``
    Send time of the setpoint − :math:`\text{ratio}\, n\, h` (release phase plus loop latency;
    the board must have it before the chunk starting at tick ``ratio`` · n is computed, one
    capture period after that tick).
``link_ack_tick``
    Board tick of the first state acknowledging the setpoint, i.e. the end of the first board
    chunk that applied it (nominal: ``ratio`` · n + one chunk; one chunk more: applied one board
    chunk late). NaN: never applied (superseded or lost).
``link_ack_s``
    Arrival of that acknowledgement − send time (end-to-end latency).
``link_vent``
    The board's heartbeat-vent flag in the measurement's state (1: vented).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

COLUMNS = (
    "link_state_tick",
    "link_state_age_s",
    "link_frame",
    "link_frame_age_s",
    "link_frame_advance",
    "link_frames_rx",
    "link_states_rx",
    "link_dropped",
    "link_send_s",
    "link_ack_tick",
    "link_ack_s",
    "link_vent",
)
_C = {name: i for i, name in enumerate(COLUMNS)}
_OBSERVED = np.array([_C[c] for c in (*COLUMNS[:8], "link_vent")])


class LinkSteps:
    """The per-step link records of the current run (see the module docstring).

    Parameters
    ----------
    capacity : int
        Rows preallocated (a run's steps; grows by doubling between runs' steps if exceeded).
    """

    def __init__(self, capacity: int = 1024) -> None:
        self.rows = np.full((max(1, capacity), len(COLUMNS)), math.nan)
        self.n = 0
        self.first_seq = 0
        self.frames_rx = 0
        self.states_rx = 0
        self.dropped = 0
        self._last_frame = math.nan
        self._seen = np.full(len(_OBSERVED), math.nan)
        self._send_at: NDArray[np.float64] = np.zeros(self.rows.shape[0])

    def start(self, first_seq: int) -> None:
        """A new run: its first setpoint will carry sequence number ``first_seq``."""
        self.rows[: self.n] = math.nan
        self.n, self.first_seq = 0, first_seq
        self.frames_rx = self.states_rx = self.dropped = 0
        self._last_frame = math.nan

    def observed(
        self,
        state_tick: int,
        state_age_s: float,
        frame: int,
        frame_age_s: float,
        vent: bool,
    ) -> None:
        """The measurement the next step's policy sees (called when it is taken)."""
        s = self._seen
        s[0], s[1], s[2], s[3] = state_tick, state_age_s, frame, frame_age_s
        s[4] = frame - self._last_frame if frame >= 0 else math.nan
        s[5], s[6], s[7], s[8] = self.frames_rx, self.states_rx, self.dropped, float(vent)
        self._last_frame = float(frame) if frame >= 0 else math.nan
        self.frames_rx = self.states_rx = self.dropped = 0

    def sent(self, seq: int, send_s: float, tick_s: float) -> None:
        """Setpoint ``seq`` left at ``send_s`` [s, stack clock]; ``tick_s`` is the time of the
        board tick the step is due at [s, stack clock]."""
        if self.n >= self.rows.shape[0]:
            self._grow()
        row = self.rows[self.n]
        row[_OBSERVED] = self._seen
        row[_C["link_send_s"]] = send_s - tick_s
        self._send_at[self.n] = send_s
        self.n += 1

    def acknowledged(self, seq: int, tick: int, arrival_s: float) -> None:
        """The first state acknowledging setpoint ``seq`` (board tick ``tick``) arrived at
        ``arrival_s`` [s, stack clock]."""
        i = seq - self.first_seq
        if 0 <= i < self.n:
            self.rows[i, _C["link_ack_tick"]] = tick
            self.rows[i, _C["link_ack_s"]] = arrival_s - self._send_at[i]

    def _grow(self) -> None:
        extra = np.full_like(self.rows, math.nan)
        self.rows = np.concatenate([self.rows, extra])
        self._send_at = np.concatenate([self._send_at, np.zeros(extra.shape[0])])

    def columns(self, n: int) -> dict[str, NDArray[np.float64]]:
        """The first ``n`` rows as named columns (NaN rows past the steps recorded)."""
        out = np.full((n, len(COLUMNS)), math.nan)
        k = min(n, self.n)
        out[:k] = self.rows[:k]
        return {name: out[:, i].copy() for i, name in enumerate(COLUMNS)}
