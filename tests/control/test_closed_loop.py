"""Nominal closed loop: realised vs ideal, match with the controller, stability over the grid."""

from __future__ import annotations

import numpy as np
import pytest
from _control_standin import AxisPlant, StandInModel

from softarm.control.closed_loop import (
    ideal_closed_loop,
    ideal_closed_loop_discrete,
    nominal_closed_loop,
    realised_closed_loop,
    stability_grid,
    stability_table,
)
from softarm.control.feedback import FeedbackConfig, FeedbackController

MODEL = StandInModel()
CFG = FeedbackConfig()
DT = CFG.dt_s


def _freq_discrete(cl, w: np.ndarray) -> np.ndarray:
    z = np.exp(1j * w * DT)
    n = cl.A.shape[0]
    return np.array(
        [(cl.C @ np.linalg.solve(zi * np.eye(n) - cl.A, cl.B) + cl.D)[0, 0] for zi in z]
    )


@pytest.mark.parametrize("axis", ["alpha", "beta"])
@pytest.mark.parametrize("mass", [0.0, 0.3])
def test_realised_closed_loop_close_to_ideal_below_rolloff(axis: str, mass: float) -> None:
    # The realised loop gain is the ideal κη/(s(Ts+1)) times the roll-off 1/(τ_f s + 1) and the
    # sample-and-hold lag e^{-s dt/2} (plus O((w dt)²) and the near-exact cancellation). To first
    # order ΔL/L ≈ −jw(τ_f + dt/2), hence ΔT_cl ≈ T_cl·S·ΔL/L with S = 1 − T_cl:
    #     |ΔT_cl(jw)| ≲ |T_cl S| · w (τ_f + dt/2).
    # Tolerance: 1.5 × that (second-order terms grow to ≈ 30 % at w = 10 rad/s) + 1e-3 for
    # the imperfect discrete cancellation. The test covers w ≤ 10 rad/s ≈ κη, a decade below the
    # 100 rad/s roll-off.
    pbar = 1.1
    cl = realised_closed_loop(MODEL, CFG, axis, pbar, mass)
    ideal = ideal_closed_loop(MODEL, CFG, axis, pbar)
    w = np.linspace(0.05, 10.0, 80)
    t_real = _freq_discrete(cl, w)
    t_ideal = np.array([ideal(1j * wi) for wi in w]).ravel()
    lag = w * (CFG.tau_f_s + DT / 2.0)
    bound = 1.5 * np.abs(t_ideal * (1.0 - t_ideal)) * lag + 1e-3
    err = np.abs(t_real - t_ideal)
    assert np.all(err <= bound)
    assert np.max(err) > 0.02  # the roll-off and hold lag are real and visible, not zero


def test_realised_closed_loop_reproduces_the_implemented_controller() -> None:
    # Simulate FeedbackController.step on the continuous stand-in plant (RK4, 1 ms substeps,
    # error ~1e-10) and compare with the closed-loop matrices: equal up to the integrator error.
    mass, pbar = 0.2, 1.1
    ctrl = FeedbackController(MODEL, FeedbackConfig(dp_limit_bar=10.0))
    plant = AxisPlant(MODEL.axis_params("beta", pbar), MODEL.inertia(mass))
    cl = realised_closed_loop(MODEL, ctrl.config, "beta", pbar, mass)
    r = 0.3 * np.sin(np.arange(150) * DT * 4.0) + 0.1
    state, y, ys = ctrl.initial_state(), 0.0, []
    for rk in r:
        ys.append(y)
        state, dp, _ = ctrl.step(state, (0.0, float(rk)), (0.0, y), pbar, mass)
        y = plant.step(dp[1])
    z = np.zeros(cl.A.shape[0])
    ys_cl = []
    for rk in r:
        ys_cl.append(float(cl.C[0] @ z + cl.D[0, 0] * rk))
        z = cl.A @ z + cl.B[:, 0] * rk
    np.testing.assert_allclose(ys, ys_cl, atol=1e-8)


def test_realised_closed_loop_has_unit_dc_gain_and_markov_matches_statespace() -> None:
    cl = realised_closed_loop(MODEL, CFG, "alpha", 1.1, 0.1)
    n = cl.A.shape[0]
    dc = (cl.C @ np.linalg.solve(np.eye(n) - cl.A, cl.B) + cl.D)[0, 0]
    assert dc == pytest.approx(1.0, abs=1e-9)  # integral action: zero steady-state error
    h = cl.markov(30)
    assert h[0] == 0.0  # strictly proper: r_k affects y from k + 1 on
    imp = np.zeros(30)
    imp[0] = 1.0
    z = np.zeros(n)
    for k in range(30):
        assert h[k] == pytest.approx(float(cl.C[0] @ z + cl.D[0, 0] * imp[k]), abs=1e-14)
        z = cl.A @ z + cl.B[:, 0] * imp[k]
    sys = cl.to_statespace()
    assert sys.dt == DT and sys.nstates == n


def test_scheduling_makes_the_closed_loop_nearly_mass_independent() -> None:
    # With the controller scheduled on the true mass, the mass enters the discrete loop only via
    # the ZOH sampling zeros and the O((p dt)^3/12) mismatch between Tustin zeros and the sampled
    # plant poles: the unit-step responses for m = 0 and 0.3 kg differ by < 5 % (found ≈ 2.5 %).
    # A controller left at m = 0 on the loaded plant gives a clearly different loop (> 10 %).
    def step(**kw) -> np.ndarray:
        return np.cumsum(realised_closed_loop(MODEL, CFG, "alpha", 1.1, **kw).markov(150))

    s0 = step(mass_kg=0.0)
    assert np.max(np.abs(step(mass_kg=0.3) - s0)) < 0.05
    assert np.max(np.abs(step(mass_kg=0.3, controller_mass_kg=0.0) - s0)) > 0.10


def test_ideal_discrete_is_the_two_state_exact_zoh() -> None:
    sys = ideal_closed_loop_discrete(MODEL, CFG, "alpha", 1.1)
    assert sys.nstates == 2 and sys.dt == DT
    p = MODEL.axis_params("alpha", 1.1)
    ke = CFG.kappa_alpha * p.eta
    s_poles = np.roots([p.T, 1.0, ke])
    np.testing.assert_allclose(np.sort(np.abs(sys.poles())), np.sort(np.abs(np.exp(s_poles * DT))))
    assert float(np.real(sys.dcgain())) == pytest.approx(1.0, rel=1e-12)


def test_stable_over_the_grid_with_margins() -> None:
    rows = stability_grid(MODEL, CFG, [1.0, 1.1, 1.2], [0.0, 0.15, 0.3])
    assert len(rows) == 2 * 3 * 3
    assert all(r.stable for r in rows)
    # Design expectations from the ideal loop with the 20 ms extra lag: PM ≈ 77° − 13° ≈ 64°,
    # GM ≈ 6 (phase crossover ≈ 44 rad/s). Asserted with margin for the grid spread.
    assert min(r.phase_margin_deg for r in rows) > 55.0
    assert min(r.gain_margin for r in rows) > 4.0
    assert min(r.stability_margin for r in rows) > 0.6
    table = stability_table(rows)
    assert set(table) >= {"axis", "pbar_bar", "mass_kg", "max_pole_abs", "stable"}
    assert len(table["gain_margin"]) == len(rows)


def test_measurement_delay_costs_exactly_wc_dt_of_phase() -> None:
    # A one-sample delay leaves |L| unchanged, so the gain crossover stays and the phase margin
    # drops by w_c·dt [rad]; tolerance 0.2° for the interpolation of the frequency grid.
    r0 = stability_grid(MODEL, CFG, [1.1], [0.2])
    r1 = stability_grid(MODEL, CFG, [1.1], [0.2], delay_samples=1)
    for a, b in zip(r0, r1, strict=True):
        assert b.stable
        assert b.gain_crossover_rad_s == pytest.approx(a.gain_crossover_rad_s, rel=1e-3)
        drop = np.degrees(a.gain_crossover_rad_s * DT)
        assert a.phase_margin_deg - b.phase_margin_deg == pytest.approx(drop, abs=0.2)


@pytest.mark.parametrize("bad", [-1, 2001, 1.5, True])
def test_delay_out_of_range_is_rejected(bad) -> None:
    with pytest.raises(ValueError, match="delay_samples"):
        realised_closed_loop(MODEL, CFG, "alpha", delay_samples=bad)


def test_nominal_closed_loop_is_at_pbar_1_10_for_both_axes() -> None:
    nominal = nominal_closed_loop(MODEL, CFG)
    assert set(nominal) == {"alpha", "beta"}
    assert all(cl.pbar_bar == 1.10 for cl in nominal.values())
