"""The release on a downward swing (softarm.tasks.eject_swing) and its ballistic model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from softarm.tasks.eject_landing import landing_residual
from softarm.tasks.eject_schedule import (
    EjectModel,
    beta_bound_rad,
    eject_offset,
    landing_offset,
    spread_impulses,
)
from softarm.tasks.eject_swing import ReleasePlan, plan_landing, release_plan

EM = EjectModel(0.02, 0.25, 0.08, 0.01, 4.0, 0.3479, 9.81, 30.0, 0.0, swing_min_s=0.1)
WINDOW = (0.14, 0.2)  # the default place dwell; ejection + release hold [s]
DELAY = 0.003


def _worst(em: EjectModel, m: float, plan: ReleasePlan, sigma: float = 0.0) -> float:
    lands = [plan_landing(em, m, plan, i) for i in spread_impulses(em, m, sigma)]
    return max(max(abs(y), abs(z)) for y, z in lands)


def test_swing_profile_rate_is_the_derivative_and_stays_within_the_bound() -> None:
    b_max = beta_bound_rad(EM)
    p = ReleasePlan(0.01, -0.5 * b_max, -0.5 * b_max, 0.13, 0.7, DELAY)
    ts = np.linspace(-0.2, 0.3, 2001)
    b = np.array([p.beta(t)[0] for t in ts])
    rate = np.array([p.beta(t)[1] for t in ts])
    # the rate is the derivative of the angle (central differences, O(h²) ≈ 1e-6 rad/s here)
    num = np.gradient(b, ts)
    assert np.max(np.abs(num[1:-1] - rate[1:-1])) < 1e-3 * np.max(np.abs(rate))
    assert b[0] == pytest.approx(-0.5 * b_max) and b[-1] == pytest.approx(-b_max)
    assert np.all(b >= -b_max - 1e-12) and np.all(b <= -0.5 * b_max + 1e-12)
    # the release falls at τ_r: angle δβ_s + A s(τ_r), rate A s'(τ_r)/T
    tau = 0.7
    da, br, rr = p.at_release()
    assert da == 0.01
    assert br == pytest.approx(
        -0.5 * b_max - 0.5 * b_max * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    )
    assert rr == pytest.approx(-0.5 * b_max * 30 * tau**2 * (1 - tau) ** 2 / 0.13)


def _integrated_landing(em: EjectModel, m: float, plan: ReleasePlan, impulse: float) -> np.ndarray:
    """Landing (y, z) [m] by integrating the free flight (x up) from the planned release state,
    the tip velocity differentiated numerically from the tip position along the plan."""
    a = math.radians(em.place_alpha_deg) + plan.dalpha_rad

    def tip(t: float) -> np.ndarray:
        b = math.radians(em.place_beta_deg) + plan.beta(t)[0]
        return em.radius_m * np.array(
            [math.sin(b), -math.cos(b) * math.sin(a), math.cos(b) * math.cos(a)]
        )

    t_r, h = plan.release_s, 1e-6
    pos = tip(t_r)
    vel = (tip(t_r + h) - tip(t_r - h)) / (2 * h) + impulse / m * pos / em.radius_m
    plane = em.radius_m * math.sin(math.radians(em.place_beta_deg)) - em.box_drop_m

    def rhs(_t: float, s: np.ndarray) -> np.ndarray:
        return np.array([s[3], s[4], s[5], -em.gravity_m_s2, 0.0, 0.0])

    def hit(_t: float, s: np.ndarray) -> float:
        return float(s[0] - plane)

    hit.terminal, hit.direction = True, -1  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0, 2), np.r_[pos, vel], events=hit, rtol=1e-10, atol=1e-12)
    land = sol.y_events[0][0]
    b0 = math.radians(em.place_beta_deg)
    a0 = math.radians(em.place_alpha_deg)
    centre = em.radius_m * np.array(
        [math.sin(b0), -math.cos(b0) * math.sin(a0), math.cos(b0) * math.cos(a0)]
    )
    return np.array([land[1] - centre[1], land[2] - centre[2]])


@pytest.mark.parametrize("m", [0.05, 0.1, 0.3])
@pytest.mark.parametrize("swing", [0.0, -0.06])
def test_ballistic_model_matches_an_independent_integration(m: float, swing: float) -> None:
    p = ReleasePlan(0.02, -0.07, swing, 0.13 if swing else 0.0, 0.6, DELAY)
    got = np.array(plan_landing(EM, m, p, 0.02))
    want = _integrated_landing(EM, m, p, 0.02)
    assert got == pytest.approx(want, abs=1e-6)  # the integrator's tolerance, far below 1 mm


@pytest.mark.parametrize("m", [0.2, 0.35])
def test_objects_the_static_schedule_handles_keep_it(m: float) -> None:
    p = release_plan(EM, m, 0.005, window_s=WINDOW, release_s=DELAY)
    assert (p.dalpha_rad, p.dbeta_rad) == eject_offset(EM, m, sigma_kg=0.005)
    assert p.swing_s == 0.0 and p.at_release()[2] == 0.0


def test_a_light_object_gets_a_swing_within_target_and_window() -> None:
    m, sigma = 0.05, 0.005
    static = ReleasePlan(*eject_offset(EM, m, sigma_kg=sigma), release_s=DELAY)
    assert _worst(EM, m, static, sigma) > EM.target_m  # the static bound saturates
    p = release_plan(EM, m, sigma, window_s=WINDOW, release_s=DELAY)
    assert p.swing_s >= EM.swing_min_s  # type: ignore[operator]
    assert _worst(EM, m, p, sigma) <= EM.target_m
    assert p.at_release()[2] < 0  # moving down at the release
    start = p.release_s - p.swing_tau * p.swing_s
    end = p.release_s + (1 - p.swing_tau) * p.swing_s
    assert start >= -WINDOW[0] - 1e-12 and end <= WINDOW[1] + 1e-12
    assert p.dbeta_rad + p.swing_rad == pytest.approx(-beta_bound_rad(EM))
    # without the swing option: the static schedule
    em0 = EjectModel(0.02, 0.25, 0.08, 0.01, 4.0, 0.3479, 9.81, 30.0, 0.0)
    assert release_plan(em0, m, sigma, window_s=WINDOW, release_s=DELAY) == static


def test_the_swing_lowers_the_miss_rate_over_the_ejector_spread() -> None:
    """Monte-Carlo over the impulse I (1 + 0.25 N(0, 1)): landings outside the 30 mm allowance."""
    m = 0.05
    rng = np.random.default_rng(3)
    f = np.maximum(0.1, 1 + 0.25 * rng.standard_normal(4000))
    static = ReleasePlan(*eject_offset(EM, m))
    swing = release_plan(EM, m, window_s=WINDOW, release_s=DELAY)

    def misses(p: ReleasePlan) -> int:
        return sum(max(abs(v) for v in plan_landing(EM, m, p, 0.02 * fi)) > 0.03 for fi in f)

    n_static, n_swing = misses(static), misses(swing)
    # static: ~0.7 % (the 2.5σ tail); binomial σ of 4000 draws ≈ 5: the drop is far outside it
    assert n_static >= 10 and n_swing <= n_static // 4
    centre = np.array(plan_landing(EM, m, swing, 0.02))
    assert np.max(np.abs(centre)) < np.max(
        np.abs(landing_offset(EM, m, static.dalpha_rad, static.dbeta_rad, 0.02))
    )


def test_residual_of_a_tip_tracking_the_swing_is_zero() -> None:
    dt = 0.02
    p = release_plan(EM, 0.05, window_s=WINDOW, release_s=DELAY)
    assert p.swing_s > 0
    a = math.radians(30.0) + p.dalpha_rad
    frame_s = -0.005  # frame E captured 5 ms before the command
    frames = [(a, p.beta(frame_s - k * dt)[0]) for k in (2, 1, 0)]
    assert landing_residual(EM, 0.05, p, frames, dt, frame_s) == pytest.approx((0, 0), abs=1e-12)
    # a tip lagging the swing by 10 ms is higher and slower down: it lands farther out, along
    # the radial direction at α = 30° (−y, +z)
    lag = [(a, p.beta(frame_s - k * dt - 0.01)[0]) for k in (2, 1, 0)]
    ry, rz = landing_residual(EM, 0.05, p, lag, dt, frame_s)  # type: ignore[misc]
    assert ry < -1e-4 and rz > 1e-4


def test_swing_share_weighs_the_samples_measured_on_swings() -> None:
    from softarm.tasks.eject_landing import LandingResidual, fit_landing_residual

    static = fit_landing_residual(
        [(0.05, 0.0, 0.0), (0.06, 0.0, 0.0), (0.3, 0.0, 0.0)], (0.05, 0.35)
    )
    assert static is not None and static.swing_share(0.05) == 0.0
    mixed = LandingResidual((0.05, 0.055, 0.3), (0.0,) * 3, (0.0,) * 3, 0.0375, (-0.7, -0.5, 0.0))
    assert mixed.swing_share(0.05) > 0.99 and mixed.swing_share(0.3) < 0.01
    assert LandingResidual((0.05,), (0.0,), (0.0,), 0.04).swing_share(0.05) == 0.0  # old file


def test_policy_swings_a_light_object_unless_the_learning_measured_static_releases() -> None:
    from softarm.backends.base import Measurement
    from softarm.config import PickAndPlace
    from softarm.control.feedback import FeedbackConfig
    from softarm.tasks import cycle as cy
    from softarm.tasks.eject_landing import LandingResidual
    from softarm.tasks.grip_policy import GripScheduledPolicy
    from tests.test_pick_place_trials import _model

    dt = 0.02
    c = cy.build_cycle(PickAndPlace(), 0.05, (1.0, 1.2), dt_s=dt)
    t = c.trajectory
    e = t.phase("E").start

    def run(residual: LandingResidual | None) -> tuple[GripScheduledPolicy, list[float]]:
        pol = GripScheduledPolicy(
            _model(), FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0), t, None, c.vacuum, 3.0,
            load_kg=0.05, release_start=e, grip_on_bar=-0.2, grip_off_bar=-0.1, ramp_steps=5,
            eject=EM, eject_residual=residual,
        )  # fmt: skip
        betas = []
        for k in range(t.phase("return").start):
            m = Measurement(
                k * 20, k * dt, k, k * dt, math.radians(30.0), 0.0, True, vacuum_bar=-0.6
            )
            betas.append(pol.command(k, k * dt, m)[1]["eject_offset_beta_rad"])
        return pol, betas

    pol, betas = run(None)  # learning: no residual yet, the swing is planned
    assert pol.plan.swing_s > 0 and pol.plan.at_release()[2] < 0
    dwell = t.phase("place_dwell").start
    for k in range(dwell, len(betas)):  # the β offset follows the plan from the place dwell on
        assert betas[k] == pytest.approx(pol.plan.beta((k - e) * dt)[0], abs=1e-12)
    assert min(betas) >= -beta_bound_rad(EM) - 1e-12
    zeros = (0.0,) * 3
    learnt_static = LandingResidual((0.04, 0.05, 0.06), zeros, zeros, 0.0375, zeros)
    pol2, _ = run(learnt_static)  # trials from a state learnt on static releases: static
    assert pol2.plan.swing_s == 0.0
    assert (pol2.plan.dalpha_rad, pol2.plan.dbeta_rad) == eject_offset(EM, 0.05)
    learnt_swing = LandingResidual((0.04, 0.05, 0.06), zeros, zeros, 0.0375, (-0.7,) * 3)
    assert run(learnt_swing)[0].plan == pol.plan
