"""Discrete PID pressure loop against a hand computation."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.control.pressure_pid import (
    P_CEIL,
    S_INT,
    initial_state,
    make_gains,
    pid_step,
)


def test_against_hand_computation() -> None:
    # Kp = 2, Ki = 10, Kd = 0.01, τd = 0.002 s, h = 0.001 s, limit 1, exhaust gain 1
    g = make_gains(2.0, 10.0, 0.01, 0.002, 1.0, 0.001)
    s = initial_state()
    # tick 0: meas 1.0, sp 1.1. Filter starts at the first sample: derivative 0.
    # e = 0.1, v = 2*0.1 + 0 - 0 = 0.2; I = 10 * 0.001 * 0.1 = 0.001
    u0 = pid_step(g, s, 1.1, 1.0)
    assert u0 == pytest.approx(0.2, abs=1e-15)
    assert s[S_INT] == pytest.approx(0.001, abs=1e-15)
    # tick 1: meas 1.02; raw rate 20 bar/s; filter gain h/(τd+h) = 1/3 -> 20/3
    # e = 0.08; v = 0.16 + 0.001 - 0.01*20/3 = 0.094333...; I = 0.001 + 0.0008
    u1 = pid_step(g, s, 1.1, 1.02)
    assert u1 == pytest.approx(0.16 + 0.001 - 0.01 * 20.0 / 3.0, abs=1e-15)
    assert s[S_INT] == pytest.approx(0.0018, abs=1e-15)


def test_saturation_and_anti_windup() -> None:
    g = make_gains(5.0, 100.0, 0.0, 0.002, 1.0, 0.001)
    s = initial_state()
    for _ in range(1000):  # a large error for one second: output saturated throughout
        u = pid_step(g, s, 3.0, 1.0)
        assert u == 1.0
    # conditional integration: the integrator did not grow while saturated
    assert s[S_INT] == 0.0
    # once the error changes sign the output leaves saturation at once
    assert pid_step(g, s, 1.0, 1.1) == pytest.approx(-0.5, abs=1e-12)


def test_integrator_clamped_to_output_range() -> None:
    g = make_gains(0.0, 1000.0, 0.0, 0.002, 0.8, 0.001)
    s = initial_state()
    for _ in range(100):
        pid_step(g, s, 1.0, 0.9)
    assert s[S_INT] == pytest.approx(0.8)


def test_exhaust_gain_scales_negative_commands() -> None:
    g = make_gains(2.0, 0.0, 0.0, 0.002, 1.0, 0.001, exhaust_gain=4.0)
    assert pid_step(g, initial_state(), 1.0, 1.05) == pytest.approx(-0.4)
    assert pid_step(g, initial_state(), 1.05, 1.0) == pytest.approx(0.1)


def test_bad_gains_refused() -> None:
    with pytest.raises(ValueError, match="dt > 0"):
        make_gains(1.0, 1.0, 0.0, 0.002, 1.0, 0.0)
    with pytest.raises(ValueError, match="ceiling_lead_s >= 0"):
        make_gains(1.0, 1.0, 0.0, 0.002, 1.0, 0.001, ceiling_lead_s=-0.001)
    g = make_gains(1, 1, 1, 1, 1, 1)
    assert np.all(np.isfinite(g[:P_CEIL]))
    assert g[P_CEIL] == np.inf  # no ceiling unless one is given


def _wound_up(g: np.ndarray, y: float) -> np.ndarray:
    """A loop state at ``y`` [bar], at rest, with the integrator at +0.3."""
    s = initial_state()
    pid_step(g, s, y, y)
    s[S_INT] = 0.3
    return s


def test_fill_ceiling_vents_above_it_and_leaves_the_loop_alone_below() -> None:
    """Kp = 4, Ki = 100, exhaust gain 4, ceiling 3.0 bar, lead 2 ms, h = 1 ms."""
    free = make_gains(4.0, 100.0, 0.0, 0.002, 1.0, 0.001, exhaust_gain=4.0)
    ceil = make_gains(4.0, 100.0, 0.0, 0.002, 1.0, 0.001, 4.0, 3.0, 0.002)
    # below the ceiling, at rest: the same command and integrator as without it
    a, b = _wound_up(free, 2.9), _wound_up(ceil, 2.9)
    assert pid_step(ceil, b, 2.95, 2.9) == pid_step(free, a, 2.95, 2.9)
    assert b[S_INT] == a[S_INT]
    # 0.01 bar above it at rest, the integrator holding the fill valve open: the loop alone
    # keeps filling (0.3 - 4 * 0.01 > 0); the ceiling vents, -g_ex Kp (y - p_c) = -0.16
    assert pid_step(free, _wound_up(free, 3.01), 3.0, 3.01) == pytest.approx(0.26)
    assert pid_step(ceil, _wound_up(ceil, 3.01), 3.0, 3.01) == pytest.approx(-0.16, abs=1e-12)
    # the lead: from 2.9 to 2.99 bar in one tick, 90 bar/s raw, 30 bar/s after the filter
    # (h / (tau_d + h) = 1/3), predicts 2.99 + 0.002 * 30 = 3.05 bar: u = -16 * 0.05
    s = _wound_up(ceil, 2.9)
    assert pid_step(ceil, s, 3.0, 2.99) == pytest.approx(-0.8, abs=1e-12)
    # the integrator does not grow while the ceiling holds the valve (e = +0.01 there)
    assert s[S_INT] == 0.3
    # without the lead the same sample is below the ceiling: the loop's own command
    lag = make_gains(4.0, 100.0, 0.0, 0.002, 1.0, 0.001, 4.0, 3.0, 0.0)
    assert pid_step(lag, _wound_up(lag, 2.9), 3.0, 2.99) == pytest.approx(0.34)
