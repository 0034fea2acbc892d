"""The real-time runner's release grid phased to the board (NetBackend.release_origin)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from softarm.backends.base import Command, Measurement
from softarm.backends.net import NetBackend
from softarm.net.config import Net
from softarm.runner import run
from softarm.timing import Clock
from tests.net_support import HOLD_BAR, Hold

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime


def _backend(phase_s: float = 0.001) -> NetBackend:
    b = NetBackend(Net(release_phase_s=phase_s), Clock(1000, 50))
    b.sock.close()
    return b


def test_origin_is_the_phase_after_the_acknowledgement() -> None:
    b = _backend(0.001)
    b._state_rx = 100.0
    assert b.release_origin(100.0002) == pytest.approx(100.001, abs=1e-12)


def test_a_late_start_skips_whole_periods_and_keeps_the_phase() -> None:
    b = _backend(0.0015)
    b._state_rx = 100.0
    t0 = b.release_origin(100.047)  # 47 ms after the ack: the third period's phase
    assert t0 == pytest.approx(100.0615, abs=1e-12)
    assert t0 >= 100.047
    assert math.isclose(((t0 - 100.0015) / 0.02) % 1.0, 0.0, abs_tol=1e-9)


def test_phase_is_range_checked() -> None:
    with pytest.raises(ValueError, match="release_phase_s"):
        Net(release_phase_s=0.006)


class _Paced:
    """A real-time backend without send/receive whose release origin is 30 ms from now."""

    realtime = True
    clock = Clock(1000, 50)

    def __init__(self) -> None:
        self.asked: list[float] = []
        self.origin = math.nan

    def release_origin(self, now: float) -> float:
        self.asked.append(now)
        self.origin = now + 0.03
        return self.origin

    def _meas(self) -> Measurement:
        return Measurement(0, 0.0, 0, 0.0, 0.0, 0.0, True, HOLD_BAR.copy(), 0.0)

    def reset(self, sp: np.ndarray, settle_s: float = 0.0) -> Measurement:
        return self._meas()

    def step(self, cmd: Command) -> Measurement:
        return self._meas()

    def close(self) -> None:
        pass


def test_runner_releases_step_zero_at_the_backend_origin() -> None:
    b = _Paced()
    t_before = time.perf_counter()
    log = run(b, Hold(), 3, HOLD_BAR, 0.0)
    assert len(b.asked) == 1 and b.asked[0] >= t_before
    # step 0 woke at or after the origin (30 ms later than "now"), never before it
    assert log.info["rt_wake_late_s"][0] >= 0.0
    assert log.info["rt_loop_latency_s"][0] >= 0.0
    assert log.realtime["steps"] == 3
