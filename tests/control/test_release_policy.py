"""The grip-scheduled policy with the release feedforward: feedforward and schedule in step with
the ejection command, and the timing update from the measured release."""

from __future__ import annotations

import math

import pytest
from _control_standin import StandInModel

from softarm.backends.base import Measurement, Vacuum
from softarm.config import PickAndPlace
from softarm.control.feedback import FeedbackConfig
from softarm.control.release_timing import ReleaseTiming
from softarm.tasks.cycle import build_cycle
from softarm.tasks.grip_policy import GripScheduledPolicy

MODEL = StandInModel()
LOAD = 0.2


def _policy(release: ReleaseTiming | None) -> tuple[GripScheduledPolicy, int]:
    cycle = build_cycle(PickAndPlace(), LOAD, MODEL.pbar_range_bar, dt_s=0.02)
    t = cycle.trajectory
    pol = GripScheduledPolicy(
        MODEL, FeedbackConfig(), t, None, cycle.vacuum, 3.0,
        load_kg=LOAD, release_start=t.phase("E").start, grip_on_bar=-0.2, grip_off_bar=-0.1,
        ramp_steps=5, release=release,
    )  # fmt: skip
    return pol, cycle.vacuum.index(Vacuum.EJECT)


def _run(pol: GripScheduledPolicy, k_e: int, jump_rad: float = 0.0) -> dict[int, dict[str, float]]:
    """Steps up to k_E + 2 with the measured angle on the set point (and ``jump_rad`` above
    it from k_E + 1: the arm rose at the release); the cup sealed from sample 20 to the
    release."""
    t = pol.traj
    out = {}
    for k in range(k_e + 3):
        a, b = float(t.alpha_rad[k]), float(t.beta_rad[k])
        if k > k_e:
            b += jump_rad
        pv = -0.6 if 20 <= k <= k_e else 0.3 if k > k_e else 0.0
        m = Measurement(k * 20, k * 0.02, k, k * 0.02 - 0.005, a, b, True, vacuum_bar=pv)
        _, info = pol.command(k, k * 0.02, m)
        out[k] = info
    return out


def test_feedforward_follows_the_design_not_the_plan() -> None:
    pol, k_e = _policy(ReleaseTiming(0.003))
    info = _run(pol, k_e)
    d = pol.release.design if pol.release is not None else None
    assert d is not None
    for n in (-1, 0, 1, 2):
        assert info[k_e + n]["ff_mass_kg"] == pytest.approx(LOAD * (1.0 - d.weight(n)))
    # the schedule (gains) takes the load out with the clipped weight, never below 0
    assert info[k_e]["mass_kg"] == pytest.approx(LOAD * (1.0 - min(max(d.weight(0), 0), 1)))
    assert info[k_e + 2]["mass_kg"] == 0.0
    # the stand-in's 19 ms lag: most of the load's share leaves a sample before the command
    assert d.weight(-1) > 0.3


def test_without_the_release_feedforward_the_plan_ramp_stays() -> None:
    pol, k_e = _policy(None)
    info = _run(pol, k_e)
    plan = pol.traj.mass_kg
    assert info[k_e]["ff_mass_kg"] == pytest.approx(float(plan[k_e]))
    assert info[k_e - 1]["ff_mass_kg"] == pytest.approx(LOAD)


@pytest.mark.parametrize("jump_deg", [-0.3, 0.3])
def test_a_measured_rise_moves_the_delay_earlier(jump_deg: float) -> None:
    # the arm rose at the release (e = SP − y < 0): the release came before the bellows' drop,
    # so the estimate moves earlier; a sag moves it later
    timing = ReleaseTiming(0.003)
    pol, k_e = _policy(timing)
    _run(pol, k_e, jump_rad=-math.radians(jump_deg))
    assert len(timing.history) == 1
    h = timing.history[0]
    moved = timing.delay_s - 0.003
    assert moved != 0.0
    assert math.copysign(1.0, moved) == math.copysign(1.0, h["d2e_rad"] - h["predicted_rad"])
    assert (moved > 0) == (jump_deg > 0)
