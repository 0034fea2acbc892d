"""Gravity feedforward on β: value, sign, and that it leaves the integrator with no gravity work."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _control_standin import AxisPlant, StandInModel

from softarm.arm_spec import ORIENTATIONS, gravity_direction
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


def test_upright_is_the_paper_formula_bit_for_bit() -> None:
    m, pbar, beta = 0.2, 1.1, math.radians(-17.0)
    eta = MODEL.axis_params("beta", pbar).eta
    paper = gravity_torque_amplitude(MODEL, m) * math.cos(beta) / eta
    assert feedforward_pair(MODEL, beta, pbar, m, alpha_sp_rad=0.4) == (0.0, paper)
    assert feedforward_pair(MODEL, beta, pbar, m, gravity_dir=ORIENTATIONS["hanging"]) == (
        0.0,
        -paper,
    )


def test_lying_loads_alpha() -> None:
    m, pbar, a, b = 0.1, 1.05, math.radians(20.0), math.radians(-10.0)
    amp = gravity_torque_amplitude(MODEL, m)
    ff = feedforward_pair(MODEL, b, pbar, m, alpha_sp_rad=a, gravity_dir=ORIENTATIONS["lying"])
    eta_a, eta_b = (MODEL.axis_params(ax, pbar).eta for ax in ("alpha", "beta"))
    assert ff[0] == pytest.approx(amp * math.cos(a) * math.cos(b) / eta_a, rel=1e-14)
    assert ff[1] == pytest.approx(-amp * math.sin(a) * math.sin(b) / eta_b, rel=1e-14)


@pytest.mark.parametrize("seed", range(5))
def test_any_orientation_cancels_the_potential_gradient(seed: int) -> None:
    """η_i Δp_i,ff = ∂V/∂q_i with V = −(M/2 + m) g R0 (n·ĝ): checked by central differences
    (step 1e-6 rad: truncation ~1e-12, round-off ~1e-10 relative to the O(1) torque)."""
    rng = np.random.default_rng(seed)
    g_dir = gravity_direction(tuple(rng.standard_normal(3)))
    a, b = rng.uniform(-1.0, 1.0, 2)
    m, pbar = 0.2, 1.1
    amp = gravity_torque_amplitude(MODEL, m)

    def pot(al: float, be: float) -> float:
        n = np.array([math.sin(be), -math.cos(be) * math.sin(al), math.cos(be) * math.cos(al)])
        return -amp * float(n @ g_dir)

    h = 1e-6
    grad = (
        (pot(a + h, b) - pot(a - h, b)) / (2 * h),
        (pot(a, b + h) - pot(a, b - h)) / (2 * h),
    )
    ff = feedforward_pair(MODEL, b, pbar, m, alpha_sp_rad=a, gravity_dir=g_dir)
    for i, ax in enumerate(("alpha", "beta")):
        assert ff[i] * MODEL.axis_params(ax, pbar).eta == pytest.approx(grad[i], abs=1e-8)
