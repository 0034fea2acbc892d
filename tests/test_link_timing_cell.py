"""The in-process reproduction of the link's step timing (benchmarks/link_timing_cell.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from softarm.backends.base import Command
from softarm.sim.cell import TwinCell
from softarm.simconfig import SimConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from link_timing_cell import LinkTimingCell

SP = [np.array([1.0 + 0.3 * np.sin(0.3 * k), 1.0, 1.2 - 0.2 * np.cos(0.2 * k)]) for k in range(30)]


def _angles(backend, trial: int = 3) -> np.ndarray:
    backend.reset(np.ones(3), 0.2, trial=trial)
    return np.array(
        [[m.alpha_rad, m.beta_rad, m.frame] for m in map(backend.step, map(Command, SP))]
    )


@pytest.mark.parametrize("noisy", [False, True])
def test_no_artefact_is_the_plain_twin(quiet_cfg: SimConfig, cfg: SimConfig, noisy: bool) -> None:
    """Bit for bit, with the twin's noise too: only a step's last chunk draws a fresh pressure
    sample (as the sim-server's board does), so the chunks keep the twin's noise stream."""
    c = cfg if noisy else quiet_cfg
    plain = _angles(TwinCell(c, 4).backend())
    chunked = _angles(LinkTimingCell(c, 4).backend())
    assert np.array_equal(plain, chunked)


def test_always_stale_reads_the_frame_one_capture_period_old(cfg: SimConfig) -> None:
    fresh = _angles(LinkTimingCell(cfg, 4).backend())
    stale = _angles(LinkTimingCell(cfg, 4, p_stale=1.0).backend())
    assert np.array_equal(stale[:, 2], fresh[:, 2] - 1)  # one 200 Hz frame older, every step
    assert not np.array_equal(stale[:, :2], fresh[:, :2])


def test_always_late_changes_the_motion_not_the_frames(cfg: SimConfig) -> None:
    fresh = _angles(LinkTimingCell(cfg, 4).backend())
    late = _angles(LinkTimingCell(cfg, 4, p_late=1.0).backend())
    assert np.array_equal(late[:, 2], fresh[:, 2])
    assert np.abs(late[:, :2] - fresh[:, :2]).max() > 0


def test_probabilities_are_range_checked(cfg: SimConfig) -> None:
    with pytest.raises(ValueError, match="p_late"):
        LinkTimingCell(cfg, 0, p_late=1.5)
