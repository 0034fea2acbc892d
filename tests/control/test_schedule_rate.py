"""The scheduled-load analysis: frozen stability, the certified rate and the step gain."""

from __future__ import annotations

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.control.closed_loop import realised_closed_loop
from softarm.control.feedback import FeedbackConfig
from softarm.control.schedule_rate import _lyap_factor, rate_bound, step_gain

MODEL = StandInModel()
FB = FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0)
PRIOR = (0.05, 0.35)
LEVELS = [1.1]


def test_the_certified_rate_is_the_edge_of_the_step_gain() -> None:
    r = rate_bound(MODEL, FB, PRIOR, pbar_levels=LEVELS)
    delta = r * FB.dt_s
    assert 0.0 < delta < PRIOR[1] - PRIOR[0]
    assert step_gain(MODEL, FB, PRIOR, delta, pbar_levels=LEVELS) < 1.0
    # the bisection stops within 2 %: 5 % more change per step is no longer certified
    assert step_gain(MODEL, FB, PRIOR, 1.05 * delta, pbar_levels=LEVELS) >= 1.0


def test_the_lyapunov_function_decreases_along_schedules_at_the_certified_rate() -> None:
    # the claim itself, on the time-varying loop: random ±δ schedules over the grid's range,
    # random initial states, V_n = |L(m̃_n)^T x_n|^2 strictly decreasing at every step
    r = rate_bound(MODEL, FB, PRIOR, n_mass=7, pbar_levels=LEVELS)
    delta = 0.999 * r * FB.dt_s
    rng = np.random.default_rng(3)
    m = 0.2  # plant load
    lo, hi = m - 0.015, PRIOR[1]
    for axis in ("alpha", "beta"):
        for _ in range(4):
            mc = float(rng.uniform(lo, hi))
            loop = realised_closed_loop(MODEL, FB, axis, 1.1, m, controller_mass_kg=mc)
            x = rng.standard_normal(loop.A.shape[0])
            v = float(np.sum((_lyap_factor(loop.A, 0.2).T @ x) ** 2))
            for _ in range(60):
                A = realised_closed_loop(MODEL, FB, axis, 1.1, m, controller_mass_kg=mc).A
                mc = float(np.clip(mc + delta * rng.choice([-1.0, 1.0]), lo, hi))
                x = A @ x
                An = realised_closed_loop(MODEL, FB, axis, 1.1, m, controller_mass_kg=mc).A
                v_next = float(np.sum((_lyap_factor(An, 0.2).T @ x) ** 2))
                assert v_next < v
                v = v_next


def test_a_jump_over_the_whole_prior_is_not_certified_but_has_a_finite_gain() -> None:
    f = step_gain(MODEL, FB, PRIOR, 0.1, pbar_levels=LEVELS)
    assert 1.0 < f < np.inf


def test_a_schedule_far_below_the_load_is_refused() -> None:
    # scheduled 0.1 kg below the load the frozen loop is unstable: no rate makes it stable
    with pytest.raises(ValueError, match="not stable"):
        rate_bound(MODEL, FB, PRIOR, pbar_levels=LEVELS, below_kg=0.3)


def test_the_contraction_share_is_validated() -> None:
    with pytest.raises(ValueError, match="contraction_share"):
        rate_bound(MODEL, FB, PRIOR, pbar_levels=LEVELS, contraction_share=1.0)
