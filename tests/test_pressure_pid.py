"""Discrete PID pressure loop against a hand computation."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.control.pressure_pid import S_INT, initial_state, make_gains, pid_step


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
    assert np.all(np.isfinite(make_gains(1, 1, 1, 1, 1, 1)))
