"""The release error floor: the first post-release error is the same for every causal controller."""

from __future__ import annotations

import math

import pytest
from _control_standin import AxisPlant, StandInModel

from softarm.control.feedback import FeedbackController
from softarm.control.feedforward import feedforward_pair
from softarm.control.release_bound import (
    free_response_rad,
    release_error_floor,
    release_torque_nm,
)
from softarm.control.tuning import tuned_config

MODEL = StandInModel()
DT = 0.02


def test_release_torque_is_the_load_gravity_torque() -> None:
    # upright arm at β = 0: the whole m g R0 acts on β, none on α; positive: the bellows' torque
    # that held the load is left over and lifts β once the load is gone
    tau = release_torque_nm(MODEL, math.radians(30.0), 0.0, 1.1, 0.2)
    assert tau["alpha"] == 0.0
    assert tau["beta"] == pytest.approx(0.2 * 9.81 * 0.3479, rel=1e-12)


def test_free_response_is_tau_h2_over_2j_for_short_horizons() -> None:
    # θ(h) = τ h²/(2J) (1 − O(d h / J, k h² / J)); at h = 2 ms the correction is < 2 %
    J = MODEL.inertia(0.0)
    h = 0.002
    got = free_response_rad(MODEL, "beta", 1.1, 0.5, h)
    assert got == pytest.approx(0.5 * h * h / (2.0 * J), rel=0.02)


@pytest.mark.parametrize("crossover", [5.0, 10.0, 30.0])
def test_first_post_release_error_does_not_depend_on_the_controller(crossover: float) -> None:
    # The stand-in β axis holds β = 0 with 0.2 kg under gravity; the load leaves just after the
    # command of step k is applied. The measurement at step k+1 is off by the floor, whatever κ.
    p = MODEL.axis_params("beta", 1.1)
    g_load = (MODEL.link_mass_kg / 2 + 0.2) * 9.81 * MODEL.radius_m
    g_empty = (MODEL.link_mass_kg / 2) * 9.81 * MODEL.radius_m
    plant = AxisPlant(p, MODEL.inertia(0.2), gravity_nm=g_load, dt=DT, substeps=200)
    fb = tuned_config(MODEL, crossover_rad_s=crossover, dp_limit_bar=5.0)
    ctrl = FeedbackController(MODEL, fb)
    ff = feedforward_pair(MODEL, 0.0, 1.1, 0.2)
    hold = g_load / p.eta
    state = ctrl.initial_state(integ_bar=(0.0, hold - ff[1]))
    plant.x[2] = g_load  # bellows torque at the static balance
    y = plant.theta
    for _ in range(5):  # at rest: the loop holds β = 0
        state, dp, _ = ctrl.step(state, (0.0, 0.0), (0.0, y), 1.1, 0.2, ff)
        y = plant.step(dp[1])
    assert abs(y) < 1e-9
    state, dp, _ = ctrl.step(state, (0.0, 0.0), (0.0, y), 1.1, 0.2, ff)
    plant.G, plant.J = g_empty, MODEL.inertia(0.0)  # the release, right after the command
    y = plant.step(dp[1])
    assert y > 0.0  # lifted
    floor = release_error_floor(MODEL, 0.0, 0.0, 1.1, 0.2, DT)["beta"]
    # tolerance: the stand-in's gravity is G cos θ (relative change < θ²/2 ≈ 2e-4)
    assert abs(math.degrees(y)) == pytest.approx(floor, rel=1e-3)
    assert floor > 0.5  # on the stand-in arm too, the floor exceeds the paper's 0.5°


@pytest.mark.parametrize(("kw", "field"), [({"mass_kg": -0.1}, "mass_kg"), ({"dt_s": 0.0}, "dt_s")])
def test_bad_inputs_name_the_field(kw: dict[str, float], field: str) -> None:
    args = {"mass_kg": 0.2, "dt_s": DT}
    args.update(kw)
    with pytest.raises(ValueError, match=field):
        release_error_floor(MODEL, 0.0, 0.0, 1.1, args["mass_kg"], args["dt_s"])
