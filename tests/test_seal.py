"""The seal of an object of unknown mass: the schedule's start and rate limits, the seal lift,
the seal detector a sample before the grip, and the configuration's checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.config import ConfigError, PickAndPlace
from softarm.control.feedback import FeedbackConfig
from softarm.control.mass_estimator import MassEstimator, MassEstimatorConfig, RateLimiter
from softarm.simconfig import load_config
from softarm.tasks import cycle as cy
from softarm.tasks.grip_policy import GripScheduledPolicy
from softarm.tasks.seal import seal_lift_weight
from tests.test_pick_place_trials import _meas, _model

DT = 0.02


def test_rate_limiter_rises_fast_and_comes_down_slowly() -> None:
    lim = RateLimiter(20.0, DT, value=0.11, down_kg_s=1.0)
    assert lim(0.33) == pytest.approx(0.33)  # up to 0.4 kg per step
    seq = [lim(0.05) for _ in range(16)]
    assert np.allclose(np.diff([0.33, *seq])[:14], -0.02)  # down by 1 kg/s x 20 ms per step
    assert seq[-1] == pytest.approx(0.05)
    sym = RateLimiter(1.0, DT, value=0.2)
    assert sym(0.0) == pytest.approx(0.18) and sym(1.0) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="down_kg_s"):
        RateLimiter(1.0, DT, down_kg_s=0.0)


def test_seal_lift_rises_from_the_seal_holds_and_eases_out_over_the_carry() -> None:
    carry = (100, 130)
    w = np.array([seal_lift_weight(n, 60, 2, carry) for n in range(140)])
    assert np.all(w[:60] == 0.0)
    assert 0.0 < w[60] < 1.0 and w[61] == 1.0  # min-jerk over two samples from the seal
    assert np.all(w[61:100] == 1.0)
    assert np.all(np.diff(w[99:130]) < 0) and w[129] == 0.0 and np.all(w[130:] == 0.0)
    assert seal_lift_weight(80, None, 2, carry) == 0.0  # no measured seal: no lift


def test_unknown_mass_schedule_and_lift_start_at_the_seal_before_the_grip() -> None:
    model = _model()
    c = cy.build_cycle(PickAndPlace(), 0.2, (1.0, 1.2), dt_s=DT)
    t = c.trajectory
    prior = (0.05, 0.35)
    pol = GripScheduledPolicy(
        model, FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0), t, None, c.vacuum, 3.0,
        load_kg=0.2, release_start=t.phase("E").start, grip_on_bar=-0.2, grip_off_bar=-0.1,
        ramp_steps=5, estimator=MassEstimator(model, MassEstimatorConfig(dt_s=DT), prior),
        limiter=RateLimiter(20.0, DT, down_kg_s=1.0), use_estimate=True, seal_on_bar=-0.12,
        seal_lift_rad=math.radians(1.5), seal_lift_steps=2,
    )  # fmt: skip
    vac = [-0.05] * 5 + [-0.15] + [-0.4] * 4
    infos = [pol.command(k, k * DT, _meas(k, v))[1] for k, v in enumerate(vac)]
    sealed = [i["sealed"] for i in infos]
    assert sealed[:5] == [0.0] * 5 and sealed[5] == 1.0  # -0.15 bar: sealed, not yet gripped
    assert infos[5]["grip"] == 0.0 and pol.gripped_at == 6
    assert all(i["mass_kg"] == 0.0 for i in infos[:5])
    assert infos[5]["mass_kg"] == pytest.approx(0.2)  # the prior's centre until the estimate
    lift = [i["seal_lift_beta_rad"] for i in infos]
    assert lift[:5] == [0.0] * 5 and 0 < lift[5] < lift[6] == pytest.approx(math.radians(1.5))
    # the lift is part of the set point (logged with it), so the errors are taken against it
    assert infos[6]["sp_beta_rad"] == pytest.approx(float(t.beta_rad[6]) + math.radians(1.5))


def test_known_mass_has_no_seal_lift() -> None:
    model = _model()
    c = cy.build_cycle(PickAndPlace(), 0.2, (1.0, 1.2), dt_s=DT)
    t = c.trajectory
    pol = GripScheduledPolicy(
        model, FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0), t, None, c.vacuum, 3.0,
        load_kg=0.2, release_start=t.phase("E").start, grip_on_bar=-0.2, grip_off_bar=-0.1,
        ramp_steps=5, seal_on_bar=-0.12, seal_lift_rad=math.radians(1.5), seal_lift_steps=2,
    )  # fmt: skip
    infos = [pol.command(k, k * DT, _meas(k, v))[1] for k, v in enumerate([-0.05, -0.4, -0.4])]
    assert all(i["seal_lift_beta_rad"] == 0.0 for i in infos)


@pytest.mark.parametrize("value", ["-0.25", "-0.1", "-0.05"])
def test_seal_threshold_outside_its_range_is_refused(value: str) -> None:
    with pytest.raises(ConfigError, match=r"seal_on_bar must lie in \[grip_on_bar, grip_off_bar\)"):
        load_config(overrides=[f"pick_and_place.seal_on_bar={value}"])


def test_setpoint_offsets_add_the_seal_lift_to_the_release_pose() -> None:
    from softarm.runner import RunLog
    from softarm.tasks.cycle_record import eject_offsets

    eject, lift = np.linspace(0.0, 0.01, 6), np.array([0, 0.02, 0.026, 0.026, 0.01, 0.0])
    log = RunLog(info={"eject_offset_beta_rad": eject, "seal_lift_beta_rad": lift})
    assert np.allclose(eject_offsets(log, "beta", 6), eject + lift)
    assert np.allclose(eject_offsets(log, "alpha", 6), 0.0)  # logged none


def _supervised(vac: list[float]) -> tuple[GripScheduledPolicy, list[dict]]:
    """A known-mass policy with grip supervision on the default cycle, fed cup pressures."""
    c = cy.build_cycle(PickAndPlace(), 0.2, (1.0, 1.2), dt_s=DT)
    t = c.trajectory
    pol = GripScheduledPolicy(
        _model(), FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0), t, None, list(c.vacuum),
        3.0, load_kg=0.2, release_start=t.phase("E").start, grip_on_bar=-0.2,
        grip_off_bar=-0.1, ramp_steps=5, confirm_by=t.phase("adhere").stop + 5,
        retract_end=t.phase("retract").stop,
    )  # fmt: skip
    return pol, [pol.command(k, k * DT, _meas(k, v))[1] for k, v in enumerate(vac)]


def test_a_grip_during_the_retract_is_late_not_missed() -> None:
    t = cy.build_cycle(PickAndPlace(), 0.2, (1.0, 1.2), dt_s=DT).trajectory
    dwell_end, retract_end = t.phase("adhere").stop, t.phase("retract").stop
    late = dwell_end + 8  # after the dwell + 0.1 s, before the carry
    assert late < retract_end
    n = retract_end + 10
    pol, infos = _supervised([-0.05] * late + [-0.6] * (n - late))
    assert not pol.missed and all(i["missed_pick"] == 0.0 for i in infos)
    assert pol.vacuum[retract_end + 5].name == "ON"  # the carry starts gripped
    assert infos[-1]["mass_kg"] == pytest.approx(0.2)


def test_no_grip_by_the_end_of_the_retract_is_a_missed_pick() -> None:
    t = cy.build_cycle(PickAndPlace(), 0.2, (1.0, 1.2), dt_s=DT).trajectory
    retract_end = t.phase("retract").stop
    pol, infos = _supervised([-0.05] * (retract_end + 5))
    flags = [i["missed_pick"] for i in infos]
    assert flags[retract_end - 1] == 0.0 and flags[retract_end] == 1.0
    assert pol.hold_at == retract_end
    assert all(v.name == "OFF" for v in pol.vacuum[retract_end:])  # no blind carry
