"""The timing contract: integer ticks, dividing rates, sampling order, latency."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.backends.base import Command
from softarm.backends.sim import SimBackend
from softarm.simconfig import SimConfig, load_config
from softarm.timing import Clock, divides
from tests.conftest import quiet_overrides


def test_clock_ratio_and_exact_time() -> None:
    c = Clock(1000, 50)
    assert c.ratio == 20
    assert c.outer_tick(7) == 140
    # time from the integer tick is exact, never accumulated
    assert c.tick_time(10**9 + 1) == (10**9 + 1) / 1000
    acc = 0.0
    for _ in range(10**5):
        acc += c.inner_dt
    assert acc != c.tick_time(10**5)  # accumulating drifts; the clock does not
    assert c.tick_time(10**5) == 100.0


@pytest.mark.parametrize(("inner", "outer"), [(1000, 30), (1000, 0), (100, 200)])
def test_rates_that_do_not_divide_are_refused(inner: int, outer: int) -> None:
    with pytest.raises(ValueError, match="outer_rate_hz"):
        Clock(inner, outer)


def test_divides_names_the_field() -> None:
    assert divides(200, 1000, "twin.mocap.rate_hz") == 5
    with pytest.raises(ValueError, match=r"twin\.mocap\.rate_hz=300"):
        divides(300, 1000, "twin.mocap.rate_hz")


def test_setpoint_applies_from_the_outer_tick(quiet_cfg: SimConfig) -> None:
    """Step n's setpoints are used by the PID from tick 20 n on, for exactly 20 ticks."""
    sim = SimBackend(quiet_cfg, record_ticks=True)
    sim.reset(np.array([1.0, 1.0, 1.0]), settle_s=0.2)
    sim.step(Command(np.array([1.0, 1.0, 1.0])))
    sim.step(Command(np.array([1.3, 1.0, 1.0])))
    log = np.concatenate(sim.tick_log)
    sp_a = log[:, 0]
    assert np.all(sp_a[:20] == 1.0) and np.all(sp_a[20:40] == 1.3)
    # the pressure responds only after the setpoint changed (causality at the tick boundary)
    assert np.all(np.abs(log[:20, 6] - 1.0) < 0.01)
    assert log[25, 6] > 1.01


def test_motion_capture_latency_and_rate() -> None:
    cfg = load_config(overrides=[*quiet_overrides(), "twin.mocap.latency_ms=7"])
    sim = SimBackend(cfg)
    m = sim.reset(np.array([1.0, 1.0, 1.0]), settle_s=0.2)
    every = cfg.timing.inner_rate_hz // cfg.twin.mocap.rate_hz
    for _ in range(10):
        m = sim.step(Command(np.array([1.0, 1.0, 1.0])))
        age_ticks = m.tick - round(m.capture_time_s * cfg.timing.inner_rate_hz)
        # newest frame available: captured at least 7 ticks ago, and less than 7 + one frame
        assert 7 <= age_ticks < 7 + every


def test_mocap_rate_must_divide_inner_rate() -> None:
    from softarm.config import ConfigError

    with pytest.raises(ConfigError, match=r"twin\.mocap\.rate_hz"):
        load_config(overrides=["twin.mocap.rate_hz=300"])
