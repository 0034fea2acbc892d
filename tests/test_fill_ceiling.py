"""The valve board's fill ceiling (``pressure_loop.fill_ceiling``) on the twin.

A setpoint step to the limit, with the arm free to move, overshoots the limit in the chamber:
the integrator carries the fill past the setpoint, then the swinging link compresses the
bellows with the valve closed. The ceiling stops the fill at the predicted limit and vents in
proportion above it; below the limit it changes nothing.
"""

from __future__ import annotations

import numpy as np

from softarm.backends.base import Command
from softarm.sim.backend import SimBackend
from softarm.simconfig import load_config
from softarm.twin import layout as Ly

QUIET = ["twin.disturbances.enabled=false"]


def _ticks(overrides: list[str], start: list[float], target: list[float]) -> np.ndarray:
    """1 kHz log of 0.8 s at ``target`` after 2 s at ``start`` [bar]."""
    b = SimBackend(load_config(overrides=[*QUIET, *overrides]), seed=0, record_ticks=True)
    b.reset(np.array(start), settle_s=2.0)
    for _ in range(40):
        b.step(Command(np.array(target)))
    return np.concatenate(b.tick_log)


def test_ceiling_cuts_the_overshoot_of_a_step_to_the_limit() -> None:
    cfg = load_config(overrides=QUIET)
    top = cfg.safety.max_pressure_bar
    for start in (1.2, top - 0.4):
        a = [start, 1.2, 1.2]
        t = [top, 1.2, 1.2]
        free = _ticks(["pressure_loop.fill_ceiling=false"], a, t)[:, Ly.L_PTRUE].max() - top
        held = _ticks([], a, t)[:, Ly.L_PTRUE].max() - top
        assert free > 0.04  # the loop alone: 15-20 % of the step's last rise above the limit
        assert held < 0.5 * free  # measured: 0.015-0.017 bar against 0.061-0.065 bar


def test_ceiling_changes_nothing_below_the_limit() -> None:
    """A swing that stays 0.6 bar below the limit gives the same 1 kHz signals bit for bit."""
    a, t = [1.2, 1.2, 1.2], [2.4, 1.2, 1.2]
    on = _ticks([], a, t)
    off = _ticks(["pressure_loop.fill_ceiling=false"], a, t)
    assert on[:, Ly.L_PTRUE].max() < load_config().safety.max_pressure_bar - 0.5
    np.testing.assert_array_equal(on, off)
