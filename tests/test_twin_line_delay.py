"""The twin's pneumatic line (transport) delay: the setpoints reach the valve board D ticks late."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.backends.base import Command, Vacuum
from softarm.sim.backend import SimBackend
from softarm.simconfig import load_config
from softarm.twin import layout as Ly
from tests.conftest import quiet_overrides


def _run(delay_s: float, n_steps: int = 40, step_at: int = 5) -> np.ndarray:
    """Per-tick log of a quiet twin: rest at 1.1 bar, then a Δp step on bellows A at ``step_at``."""
    cfg = load_config(overrides=[*quiet_overrides(), f"twin.pneumatics.line_delay_s={delay_s}"])
    sim = SimBackend(cfg, record_ticks=True)
    rest = np.array([1.1, 1.1, 1.1])
    sim.reset(rest, settle_s=0.5)
    for n in range(n_steps):
        sp = rest + (np.array([0.3, 0.0, 0.0]) if n >= step_at else 0.0)
        sim.step(Command(sp, Vacuum.OFF))
    return np.vstack(sim.tick_log)


def test_line_delay_equals_a_later_command() -> None:
    """τ = 0.1 s is 5 outer steps: the delayed run equals the undelayed run commanded 5 steps
    later, tick for tick (same operations in the same order: equal to round-off)."""
    late, ref = _run(0.1, step_at=5), _run(0.0, step_at=10)
    cols = [Ly.L_SP, Ly.L_PTRUE, Ly.L_PTRUE + 1, Ly.L_PTRUE + 2, Ly.L_ALPHA, Ly.L_BETA]
    np.testing.assert_allclose(late[:, cols], ref[:, cols], rtol=0, atol=1e-12)


@pytest.mark.parametrize("delay_s", [0.0, 0.133, 0.6])
def test_setpoint_reaches_the_board_after_whole_ticks(delay_s: float) -> None:
    """The board's setpoint (log ``L_SP``) jumps exactly D = round(τ · 1 kHz) ticks after the
    command (outer step 5 = tick 100), also when D is not a multiple of the outer period."""
    log = _run(delay_s)
    first = int(np.argmax(log[:, Ly.L_SP] > 1.2))
    assert first == 100 + round(delay_s * 1000)


def test_no_delay_is_one_row_and_the_default() -> None:
    sim = SimBackend(load_config())
    assert sim.line.shape == (1, 3)
    assert SimBackend(load_config(overrides=["twin.pneumatics.line_delay_s=0.6"])).line.shape == (
        601,
        3,
    )
