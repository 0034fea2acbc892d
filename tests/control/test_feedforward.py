"""Gravity feedforward on β: value, sign, and that it leaves the integrator with no gravity work."""

from __future__ import annotations

import math

import pytest
from _control_standin import AxisPlant, StandInModel

from softarm.control.feedback import FeedbackController
from softarm.control.feedforward import (
    feedforward_pair,
    gravity_feedforward,
    gravity_torque_amplitude,
    static_hold_dp,
)

MODEL = StandInModel()


def test_gravity_feedforward_formula() -> None:
    m, pbar, beta = 0.2, 1.1, math.radians(30.0)
    expected = (0.2 * 9.81 * 0.3479 / 2 + m * 9.81 * 0.3479) * math.cos(beta)
    expected /= MODEL.axis_params("beta", pbar).eta
    assert gravity_feedforward(MODEL, beta, pbar, m) == pytest.approx(expected, rel=1e-14)
    assert feedforward_pair(MODEL, beta, pbar, m) == (0.0, pytest.approx(expected, rel=1e-14))
    # the loaded torque amplitude of the parameter sheet: 1.02 N·m
    assert gravity_torque_amplitude(MODEL, 0.2) == pytest.approx(1.02, abs=0.005)


def _hold(beta_sp: float, mass: float, with_ff: bool) -> tuple[float, float]:
    """β loop on the stand-in plant *with* gravity −(M/2+m) g R0 cos β; start 10° off, 10 s."""
    pbar = 1.1
    ctrl = FeedbackController(MODEL)
    g_torque = gravity_torque_amplitude(MODEL, mass)
    plant = AxisPlant(
        MODEL.axis_params("beta", pbar),
        MODEL.inertia(mass),
        gravity_nm=g_torque,
        theta0=beta_sp - math.radians(10.0),
    )
    # start from the static equilibrium of the pressure lag at the initial angle
    plant.x[2] = g_torque * math.cos(plant.theta) + plant.p.k * plant.theta
    state = ctrl.initial_state()
    y = plant.theta
    ff = feedforward_pair(MODEL, beta_sp, pbar, mass) if with_ff else (0.0, 0.0)
    info = None
    for _ in range(500):
        state, dp, info = ctrl.step(state, (0.0, beta_sp), (0.0, y), pbar, mass, ff)
        y = plant.step(dp[1])
    assert info is not None
    return y, info.integ_bar[1]


@pytest.mark.parametrize("mass", [0.0, 0.2])
def test_feedforward_holds_horizontal_pose_with_zero_integral_action(mass: float) -> None:
    # At β = 0 the stiffness needs no pressure, so with exact gravity feedforward the integrator
    # must end at 0. Slowest closed-loop mode |z| ≤ 0.975 (grid), 0.975^500 ≈ 3e-6: tolerances
    # 1e-5 rad and 1e-5 bar.
    y, integ = _hold(0.0, mass, with_ff=True)
    assert abs(y) < 1e-5
    assert abs(integ) < 1e-5
    # Without feedforward the integrator must carry the gravity torque instead: the check can fail.
    y, integ = _hold(0.0, mass, with_ff=False)
    assert abs(y) < 1e-5
    eta = MODEL.axis_params("beta", 1.1).eta
    assert integ == pytest.approx(gravity_torque_amplitude(MODEL, mass) / eta, rel=1e-4)


def test_feedforward_leaves_only_the_stiffness_to_the_integrator() -> None:
    beta_sp, mass = math.radians(25.0), 0.2
    y, integ = _hold(beta_sp, mass, with_ff=True)
    assert y == pytest.approx(beta_sp, abs=1e-5)
    p = MODEL.axis_params("beta", 1.1)
    assert integ == pytest.approx(p.k * beta_sp / p.eta, abs=1e-5)
    # static_hold_dp is the sum of the two parts
    _, dp_beta = static_hold_dp(MODEL, 0.0, beta_sp, 1.1, mass)
    assert dp_beta == pytest.approx(
        integ + gravity_feedforward(MODEL, beta_sp, 1.1, mass), abs=1e-5
    )
