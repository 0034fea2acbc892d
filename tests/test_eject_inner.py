"""A light object's release pose below the rim bound, over the box's opening
(softarm.tasks.eject_schedule.over_opening / inner_bound_rad, the descent of ReleasePlan)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm.cli import app
from softarm.config import PickAndPlace
from softarm.tasks.eject_schedule import (
    EjectModel,
    beta_bound_rad,
    eject_offset,
    inner_bound_rad,
    over_opening,
    spread_impulses,
)
from softarm.tasks.eject_swing import ReleasePlan, plan_landing, release_plan

RIM = EjectModel(0.02, 0.25, 0.08, 0.01, 4.0, 0.3479, 9.81, 30.0, 0.0)
BOX = dataclasses.replace(RIM, box_halfwidth_m=0.05)
WINDOW = (0.14, 0.2)  # the default place dwell; ejection + release hold [s]
DELAY = 0.003
SIGMA = 0.005  # the estimate's σ at 0.05 kg in the campaign's records [kg]


def _worst(em: EjectModel, m: float, plan: ReleasePlan, factors: tuple[float, ...]) -> float:
    lands = [plan_landing(em, m, plan, em.impulse_ns * f) for f in factors]
    return max(max(abs(y), abs(z)) for y, z in lands)


def test_inner_bound_puts_the_objects_bottom_on_the_opening_plane() -> None:
    b_in = inner_bound_rad(BOX)
    # tip R0 sin δβ_in below the place pose, object's bottom h_obj lower: on the plane at h
    assert BOX.radius_m * math.sin(b_in) + BOX.object_half_m == pytest.approx(BOX.box_drop_m)
    assert b_in > beta_bound_rad(BOX)
    assert inner_bound_rad(RIM) == beta_bound_rad(RIM)  # width unknown: the rim bound


def test_over_opening_is_the_footprint_inside_the_walls_with_clearance() -> None:
    a0 = math.radians(30.0)
    for da_deg, db_deg in [(0.0, -9.9), (1.0, -9.7), (3.0, -9.0), (4.0, -9.9), (-4.0, -9.0)]:
        da, db = math.radians(da_deg), math.radians(db_deg)
        r = BOX.radius_m
        y = -r * math.cos(db) * math.sin(a0 + da) + r * math.sin(a0)
        z = r * math.cos(db) * math.cos(a0 + da) - r * math.cos(a0)
        inside = max(abs(y), abs(z)) + 0.02 + 0.01 <= 0.05
        assert over_opening(BOX, da, db) is inside
    assert over_opening(BOX, math.radians(1.0), math.radians(-9.7))
    assert not over_opening(BOX, math.radians(-4.0), math.radians(-9.9))  # 24 mm along y
    assert not over_opening(RIM, 0.0, -0.17)


def test_poses_the_rim_bound_handles_are_unchanged() -> None:
    for m in (0.07, 0.1, 0.15, 0.2, 0.35):
        for sigma in (0.0, 0.005):
            assert eject_offset(BOX, m, sigma_kg=sigma) == eject_offset(RIM, m, sigma_kg=sigma)
            assert release_plan(BOX, m, sigma, window_s=WINDOW, release_s=DELAY) == release_plan(
                RIM, m, sigma, window_s=WINDOW, release_s=DELAY
            )
    assert eject_offset(BOX, 0.2) == (0.0, 0.0)  # the paper's pose


def test_light_object_goes_below_the_rim_over_the_opening_and_lands_within_target() -> None:
    m = 0.05
    _, db_rim = eject_offset(RIM, m, sigma_kg=SIGMA)
    assert db_rim == pytest.approx(-beta_bound_rad(RIM))  # the rim bound saturates
    da, db = eject_offset(BOX, m, sigma_kg=SIGMA)
    assert -inner_bound_rad(BOX) - 1e-12 <= db < -beta_bound_rad(BOX)
    assert over_opening(BOX, da, db)
    plan = release_plan(BOX, m, SIGMA, window_s=WINDOW, release_s=DELAY)
    assert plan.dbeta_rad == pytest.approx(-beta_bound_rad(BOX))  # the carry keeps the rim bound
    assert plan.dbeta_rad + plan.descent_rad == pytest.approx(db)
    assert plan.descent_s == WINDOW[0] and plan.swing_s == 0.0 and plan.moves
    factors = tuple(i / BOX.impulse_ns for i in spread_impulses(BOX, m, SIGMA))
    w_box = _worst(BOX, m, plan, factors)
    assert w_box <= BOX.target_m  # what the schedule asks
    rim_plan = release_plan(RIM, m, SIGMA, window_s=WINDOW, release_s=DELAY)
    assert _worst(RIM, m, rim_plan, factors) > RIM.target_m  # what the rim bound could not do
    # below the rim the best pose: none over the opening on a finer grid is better by > 0.5 mm
    for dbd in np.linspace(math.degrees(beta_bound_rad(BOX)), math.degrees(-db), 9):
        for dad in np.linspace(-4.0, 4.0, 33):
            cand = ReleasePlan(math.radians(dad), -math.radians(dbd))
            if over_opening(BOX, cand.dalpha_rad, cand.dbeta_rad):
                assert _worst(BOX, m, cand, factors) > w_box - 5e-4
    # the ejector's +2σ draw (the campaign's misses: 1.51, 1.56): 27.7 mm → under 20.5 mm
    assert _worst(RIM, m, rim_plan, (1.5,)) > 0.027
    assert _worst(BOX, m, plan, (1.5,)) < 0.0205


def test_an_overestimated_light_object_still_lands_with_margin() -> None:
    """The campaign's trial 17: a 0.0475 kg object estimated 0.0616 kg (+30 %, σ 5 g). Planned
    for the estimate, the pose over the opening lands the true object 21 mm out at the
    ejector's +2σ draw; the shallowest pose within the target at the estimate (−8.58°, the
    first version of this schedule) 27.6 mm (it landed 30.0 mm on the twin, 0.8 mm inside)."""
    plan = release_plan(BOX, 0.0616, SIGMA, window_s=WINDOW, release_s=DELAY)
    assert plan.at_release()[1] == pytest.approx(-inner_bound_rad(BOX))
    shallow = ReleasePlan(math.radians(1.5), math.radians(-8.58))
    assert _worst(BOX, 0.0475, plan, (1.0, 1.5)) < 0.0215
    assert _worst(BOX, 0.0475, shallow, (1.0, 1.5)) > 0.027


def test_no_place_dwell_no_descent() -> None:
    plan = release_plan(BOX, 0.05, SIGMA, window_s=(0.0, 0.2), release_s=DELAY)
    assert plan == release_plan(RIM, 0.05, SIGMA, window_s=(0.0, 0.2), release_s=DELAY)
    assert plan.descent_rad == 0.0


def test_descent_is_a_min_jerk_over_the_dwell_held_after_the_command() -> None:
    held, d, t_d = -0.144, -0.025, 0.14
    p = ReleasePlan(0.017, held, release_s=DELAY, descent_rad=d, descent_s=t_d)
    ts = np.linspace(-0.3, 0.2, 5001)
    b = np.array([p.beta(t)[0] for t in ts])
    rate = np.array([p.beta(t)[1] for t in ts])
    assert np.all(b[ts <= -t_d] == held) and np.all(b[ts >= 0.0] == pytest.approx(held + d))
    assert np.all(np.diff(b) <= 1e-15)  # monotonic down, never below the final pose
    num = np.gradient(b, ts)
    assert np.max(np.abs(num[1:-1] - rate[1:-1])) < 1e-3 * np.max(np.abs(rate))
    assert p.beta(-t_d)[1] == 0.0 and p.beta(0.0)[1] == 0.0  # at rest at both ends
    assert p.at_release() == (0.017, pytest.approx(held + d), 0.0)
    assert not ReleasePlan(0.0, held).moves


def test_box_halfwidth_bad_value_is_a_clear_error_and_null_is_the_rim_bound(tmp_path: Path) -> None:
    res = CliRunner().invoke(
        app,
        [
            "pick-and-place",
            "--out",
            str(tmp_path / "a"),
            "--set",
            "pick_and_place.box_halfwidth_m=-0.1",
        ],
    )
    assert res.exit_code == 2 and "box_halfwidth_m" in res.output
    assert not (tmp_path / "a").exists() or not any((tmp_path / "a").iterdir())
    assert PickAndPlace().box_halfwidth_m == 0.05
    assert PickAndPlace(box_halfwidth_m=None).box_halfwidth_m is None
