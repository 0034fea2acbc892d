"""Mass estimator: known m on synthetic data, the excitation gate, grip resets, rate limit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _control_standin import AxisPlant, StandInModel

from softarm.allocation import BellowsGeometry, xi
from softarm.control.feedback import FeedbackConfig, FeedbackController
from softarm.control.feedforward import gravity_feedforward
from softarm.control.mass_estimator import (
    MassEstimator,
    MassEstimatorConfig,
    RateLimiter,
    RegressorFilter,
)

MODEL = StandInModel()
PAPER = BellowsGeometry()
CFG = MassEstimatorConfig()
PBAR = 1.1
PRIOR = (0.05, 0.35)


def _run(
    mass: float,
    seconds: float,
    amp_deg: tuple[float, float],
    noise: bool = True,
    seed: int = 0,
    est: MassEstimator | None = None,
    attach_s: float | None = None,
    seal_lead: int = 0,
    geometry: BellowsGeometry | None = None,
    stated: BellowsGeometry | None = None,
) -> tuple[MassEstimator, list]:
    """Both axes of the stand-in plant (β with gravity) with load ``mass`` under the paper's
    controller (scheduled on ``mass``, gravity feedforward) tracking sines; the estimator sees
    the sampled angles (σ 0.1 mrad) and the lagged pressures ξ(p̄, τ/η) (σ 2 mbar). With
    ``attach_s`` the arm runs without load until then; the load attaches at that sample and the
    estimator is told the seal there (as the grip detector does), or ``seal_lead`` samples
    earlier (the cup pressure passes ``seal_on_bar`` before the load lifts off the tray).
    ``geometry``: the arm's bellows placement (the pressures are its ξ; default the paper's),
    ``stated``: the one the estimator is told (default ``geometry``)."""
    rng = np.random.default_rng(seed)
    pa, pb = MODEL.axis_params("alpha", PBAR), MODEL.axis_params("beta", PBAR)
    m_now = mass if attach_s is None else 0.0

    def grav_of(m: float) -> float:
        return (MODEL.link_mass_kg / 2 + m) * MODEL.gravity_m_s2 * MODEL.radius_m

    J = MODEL.inertia(m_now)
    grav = grav_of(m_now)
    plants = (AxisPlant(pa, J), AxisPlant(pb, J, gravity_nm=grav))
    plants[1].x[2] = grav  # at rest at θ = 0 against gravity: no start-up fall
    eta = (pa.eta, pb.eta)
    ctrl = FeedbackController(MODEL, FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0))
    state = ctrl.initial_state(integ_bar=(0.0, 0.0))
    if est is None:
        est = MassEstimator(MODEL, CFG, PRIOR, geometry if stated is None else stated)
        if attach_s is None:
            est.on_seal()
    out = []
    dt = CFG.dt_s
    for n in range(round(seconds / dt)):
        t = n * dt
        if attach_s is not None and n == round(attach_s / dt):
            m_now = mass
            for p in plants:
                p.J = MODEL.inertia(mass)
            plants[1].G = grav_of(mass)
        if attach_s is not None and n == round(attach_s / dt) - seal_lead:
            est.on_seal()
        ref = tuple(
            math.radians(a) * math.sin(2 * math.pi * 1.3 * t + i) for i, a in enumerate(amp_deg)
        )
        th = tuple(p.theta for p in plants)
        dp = [p.x[2] / e for p, e in zip(plants, eta, strict=True)]  # the lagged pressure
        meas_th = tuple(v + (1e-4 * rng.standard_normal() if noise else 0.0) for v in th)
        p_bar = np.array(xi(PBAR, dp[0], dp[1], geometry), float).reshape(3)
        if noise:
            p_bar = p_bar + 2e-3 * rng.standard_normal(3)
        out.append(est.update(meas_th, p_bar, PBAR))
        ff = (0.0, gravity_feedforward(MODEL, ref[1], PBAR, m_now))
        state, u, _ = ctrl.step(state, ref, th, PBAR, m_now, ff)
        for p, ui in zip(plants, u, strict=True):
            p.step(ui)
    return est, out


def test_filter_gives_exact_derivatives_of_a_polynomial() -> None:
    # F applied to u = t² (after the transient): F u = t² − 4t/λ + 6/λ², s F u its derivative,
    # s² F u = 2. The linear interpolation of the samples is exact for t² up to O(dt²).
    lam, dt = 2 * math.pi * 2.0, 0.001
    f = RegressorFilter(lam, dt, 1)
    f.step(np.array([0.0]))
    for n in range(1, 5001):
        x1, x2, x3 = f.step(np.array([(n * dt) ** 2]))
    t = 5000 * dt
    assert x1[0] == pytest.approx(t**2 - 4 * t / lam + 6 / lam**2, abs=dt**2)
    assert x2[0] == pytest.approx(2 * t - 4 / lam, abs=dt**2)
    assert x3[0] == pytest.approx(2.0, abs=lam**2 * dt**2)


@pytest.mark.parametrize("mass", [0.05, 0.2, 0.35])
def test_estimate_converges_to_the_known_mass(mass: float) -> None:
    est, out = _run(mass, 2.0, (10.0, 5.0))
    # within the larger of 10 % and 15 g (the acceptance tolerance) and within 3σ + 5 g of
    # discretisation bias (the ZOH hold of the 50 Hz samples)
    err = abs(out[-1].mass_kg - mass)
    assert err <= max(0.1 * mass, 0.015)
    assert err <= 3 * out[-1].sigma_kg + 0.005
    assert out[-1].sigma_kg < math.sqrt(est.prior_var) / 5


@pytest.mark.parametrize("mass", [0.05, 0.35])
def test_estimate_after_a_seal_is_unbiased(mass: float) -> None:
    # The load attaches while the arm moves: the filtered regressor then remembers samples
    # without the load. Regressing F z on F φ (not on F[s φ], s the load indicator) is biased
    # low until the filter forgets (about 30 % at 0.2 s for a 2 Hz filter); with the indicator
    # the estimate is unbiased from the seal on. Noise-free, so the only error is the
    # discretisation (ZOH hold; the indicator's first-order hold puts the seal half a sample
    # early): 0.4 s after the seal within 4 g, as the noise-free estimate with the load on all
    # along (test below), and within 8 % of the truth (the acceptance asks 10 %).
    _, out = _run(mass, 1.4, (10.0, 5.0), noise=False, attach_s=1.0)
    assert out[-1].mass_kg == pytest.approx(mass, abs=0.004)
    assert out[-1].mass_kg == pytest.approx(mass, rel=0.08)
    assert all(o.mass_kg == 0.0 for o in out[:50])  # no load, no estimate before the seal


def test_noise_free_estimate_is_nearly_exact() -> None:
    _, out = _run(0.2, 2.0, (10.0, 5.0), noise=False)
    assert out[-1].mass_kg == pytest.approx(0.2, abs=0.004)


def test_estimate_uses_the_stated_bellows_placement() -> None:
    # bellows at (0°, 100°, 230°), stated: the measured pressures are that placement's ξ
    # (gauge) and ξ⁻¹ of the same placement gives back the torque per η, so the noise-free
    # estimate is as exact as the paper's (above). Read through the paper's ξ⁻¹ instead (the
    # estimator without the geometry, as before this was threaded through), the same
    # pressures give a wrong Δp (Σ c_i ≠ 0: p̄ itself reads as a torque) and the 0.2 kg load
    # is off by more than half of it (here 0.74 kg; 0.06-0.08 kg for 0.21 kg on the twin).
    geo = BellowsGeometry((0.0, 100.0, 230.0))
    _, out = _run(0.2, 2.0, (10.0, 5.0), noise=False, geometry=geo)
    assert out[-1].mass_kg == pytest.approx(0.2, abs=0.004)
    est_paper, _ = _run(0.2, 2.0, (10.0, 5.0), noise=False, geometry=geo, stated=PAPER)
    assert abs(est_paper.m - 0.2) > 0.1


def test_estimator_delta_p_is_the_placement_torque_per_eta() -> None:
    # Δp the estimator forms from three measured pressures is C p of the stated placement
    # (η Δp_β channel), not eqs. (1) and (7) of the paper's
    geo = BellowsGeometry((0.0, 100.0, 230.0))
    p = np.array(xi(1.1, 0.3, -0.4, geo), float).reshape(3)
    est = MassEstimator(MODEL, CFG, PRIOR, geo)
    u, _ = est._signals((0.0, 0.0), p, PBAR)
    eta = (MODEL.axis_params("alpha", PBAR).eta, MODEL.axis_params("beta", PBAR).eta)
    assert u[2] == pytest.approx(eta[0] * 0.3, rel=1e-12)
    assert u[3] == pytest.approx(eta[1] * -0.4, rel=1e-12)
    u_paper, _ = MassEstimator(MODEL, CFG, PRIOR)._signals((0.0, 0.0), p, PBAR)
    assert abs(u_paper[3] - eta[1] * -0.4) > 0.05 * abs(eta[1] * 0.4)


def test_gate_closes_alpha_without_motion_and_beta_keeps_gravity() -> None:
    # at rest α carries no information on m (φ_α = R0² α̈ = 0); β does through g R0 cos β
    _, out = _run(0.2, 1.0, (0.0, 0.0), noise=True)
    late = out[len(out) // 2 :]
    assert not any(o.active_alpha for o in late)
    assert all(o.active_beta for o in late)
    assert late[-1].mass_kg == pytest.approx(0.2, abs=0.015)
    _, moving = _run(0.2, 1.0, (15.0, 0.0), noise=True)
    assert any(o.active_alpha for o in moving[len(moving) // 2 :])


def test_holdoff_after_the_seal_then_updates() -> None:
    est, out = _run(0.3, 0.5, (5.0, 5.0))
    n_hold = round(CFG.holdoff_s / CFG.dt_s)
    assert all(o.mass_kg == est.prior_mean for o in out[:n_hold])
    assert any(o.active_beta for o in out[n_hold:])


def test_grip_events_reset_the_estimate() -> None:
    est, out = _run(0.3, 1.0, (5.0, 5.0))
    assert out[-1].mass_kg > 0.25
    est.on_release()
    assert (est.m, est.P, est.loaded) == (0.0, 0.0, False)
    _, after = _run(0.3, 0.2, (5.0, 5.0), est=est)
    assert all(o.mass_kg == 0.0 and o.sigma_kg == 0.0 for o in after)  # no load, no update
    est.on_seal()
    assert est.m == pytest.approx(0.2)
    assert est.P == pytest.approx((0.35 - 0.05) ** 2 / 12)


def test_invalid_frame_makes_no_update() -> None:
    est, _ = _run(0.2, 1.0, (5.0, 5.0))
    m, P = est.m, est.P
    r = est.update(None, np.array(xi(PBAR, 0.0, 0.1), float).reshape(3), PBAR)
    assert r.mass_kg == m and not r.active_alpha and not r.active_beta
    assert est.P >= P  # only the random-walk growth


def test_rate_limiter_bounds_each_step() -> None:
    lim = RateLimiter(1.0, 0.02, value=0.2)
    seq = [lim(0.05) for _ in range(10)]
    assert np.allclose(np.diff([0.2, *seq])[:7], -0.02)
    assert seq[-1] == pytest.approx(0.05)
    lim.reset(0.3)
    assert lim(0.3) == 0.3
    with pytest.raises(ValueError, match="rate_kg_s"):
        RateLimiter(0.0, 0.02)


def test_calibration_refuses_non_finite_holds() -> None:
    """A hold without a valid frame gives NaN regressions: refused, never a NaN gain."""
    from softarm.control.mass_estimator import calibration

    for z0, z1, phi in ((math.nan, 1.0, 2.0), (0.1, math.nan, 2.0), (0.1, 1.0, math.nan)):
        with pytest.raises(ValueError, match="finite"):
            calibration(z0, z1, phi, 0.2)
    gain, bias = calibration(0.1, 0.5, 2.0, 0.2)
    assert gain == pytest.approx(1.0) and bias == pytest.approx(0.1)


def test_an_estimate_below_the_prior_is_pulled_to_its_end_not_reported() -> None:
    # data of a 25 g load (half the prior's lower end, as measured for 50 g objects on a loaded
    # cycle): the filter's own state goes there (within its 3σ), the reported estimate is the
    # prior's lower end, on every sample after the hold-off; inside the range it is the
    # filter's estimate
    est, out = _run(0.025, 2.0, (10.0, 5.0))
    assert est.m == pytest.approx(0.025, abs=3 * math.sqrt(est.P))
    assert est.m < PRIOR[0]
    assert all(PRIOR[0] <= o.mass_kg <= PRIOR[1] for o in out)
    assert out[-1].mass_kg == PRIOR[0]
    assert out[-1].sigma_kg == pytest.approx(math.sqrt(est.P))
    est, out = _run(0.2, 2.0, (10.0, 5.0))
    assert out[-1].mass_kg == pytest.approx(est.m, abs=1e-9)
    assert out[-1].sigma_kg == pytest.approx(math.sqrt(est.P), rel=1e-6)


def test_seal_measured_a_sample_before_the_load_hangs() -> None:
    # On the twin the cup pressure passes seal_on_bar a sample before a heavy object lifts off
    # the tray, so the load indicator s switches a sample early and F[s φ] counts a sample the
    # load did not hang in: the estimate then came out low (here 10 % at 0.2 s and 1.8 % at
    # 0.4 s after the seal for 0.35 kg, noise-free). The hold-off samples are the transition
    # window (s uniform on [0, 1] there: 1/2 in the regressor, its variance in r), which
    # leaves 4 % and 0.2 %.
    for seconds, tol in ((1.2, 0.05), (1.4, 0.01)):
        _, out = _run(0.35, seconds, (10.0, 5.0), noise=False, attach_s=1.0, seal_lead=1)
        assert out[-1].mass_kg == pytest.approx(0.35, rel=tol)
