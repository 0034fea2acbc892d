"""The mass schedule's certificate: a Lyapunov function for every schedule in S(m), by LMI."""

from __future__ import annotations

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.config import MassEstimation
from softarm.control.closed_loop import realised_closed_loop
from softarm.control.feedback import FeedbackConfig
from softarm.control.mass_estimator import RateLimiter
from softarm.control.schedule_rate import (
    ScheduleCertificate,
    certify_loop,
    certify_schedule,
    frozen_floor,
    scheduled_floor,
)

MODEL = StandInModel()
FB = FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0)
PRIOR = (0.15, 0.35)  # the stand-in's slower pressure lag leaves less room than the twin's
UPPER = 0.45
SHARE = 0.5
LEVELS = [1.1]
CENTRE = 0.5 * (PRIOR[0] + PRIOR[1])
ME = MassEstimation()  # the configured limiter: 20 kg/s up, 1 kg/s down
N_EXC = 5  # the seal excursion: 2 hold-off samples at the centre, 3 limiter steps down
V_LO = CENTRE - 3 * ME.rate_down_kg_s * FB.dt_s


@pytest.fixture(scope="module")
def cert() -> ScheduleCertificate:
    return certify_schedule(MODEL, FB, PRIOR, SHARE, UPPER, (V_LO, N_EXC), LEVELS, n_verify=31)


def _A(axis: str, m: float, v: float) -> np.ndarray:
    return realised_closed_loop(MODEL, FB, axis, LEVELS[0], m, controller_mass_kg=v).A  # type: ignore[arg-type]


def _v(L: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum((L.T @ x) ** 2))


def test_the_default_limiter_and_arbitrary_jumps_inside_s_decrease_v(
    cert: ScheduleCertificate,
) -> None:
    # the claim itself on the time-varying loop, at plant loads between the verified ones:
    # schedules from the rate limiter at the configured rates (20 kg/s up, 1 kg/s down), and
    # jumps anywhere in S(m) at every step; V_n = |L(m)^T x_n|^2 falls by g^2 at every step
    assert cert.certified
    g = cert.decay
    assert g < 1.0
    me = ME
    rng = np.random.default_rng(5)
    for loop in cert.loops:
        for m in rng.uniform(*PRIOR, size=3):
            lo = scheduled_floor(MODEL, FB, float(m), SHARE, LEVELS)
            L = loop.factor(float(m))
            limiter = RateLimiter(
                me.rate_limit_kg_s, FB.dt_s, 0.5 * (lo + UPPER), me.rate_down_kg_s
            )
            for kind in ("limiter", "jumps"):
                x = rng.standard_normal(L.shape[0])
                v = _v(L, x)
                for _ in range(80):
                    target = float(rng.uniform(lo, UPPER))
                    mc = limiter(target) if kind == "limiter" else target
                    assert lo - 1e-12 <= mc <= UPPER + 1e-12
                    x = _A(loop.axis, float(m), mc) @ x
                    v_next = _v(L, x)
                    assert v_next <= g**2 * v * (1.0 + 1e-9)
                    v = v_next


def test_the_seal_excursion_is_bounded_by_its_computed_gain(cert: ScheduleCertificate) -> None:
    # the heavy loads start outside S(m): the centre is below a(m); any N samples in
    # [v_lo, upper] then any schedule in S(m): |x_n|_P <= max(G, 1) g^(n+1-N) |x_0|_P
    hi = PRIOR[1]
    a_hi = scheduled_floor(MODEL, FB, hi, SHARE, LEVELS)
    assert cert.excursion_outside_from_kg is not None
    assert V_LO < CENTRE < a_hi
    assert 1.0 < cert.excursion_gain < np.inf  # the excursion costs something, but finitely
    G, g = cert.excursion_gain, cert.decay
    rng = np.random.default_rng(2)
    for loop in cert.loops:
        L = loop.factor(hi)
        for kind in ("centre then jumps", "random"):
            x0 = rng.standard_normal(L.shape[0])
            x = x0.copy()
            for n in range(60):
                if n < N_EXC:
                    mc = CENTRE if kind != "random" and n < 2 else float(rng.uniform(V_LO, UPPER))
                else:
                    mc = float(rng.uniform(a_hi, UPPER))
                x = _A(loop.axis, hi, mc) @ x
                bound = max(G, 1.0) * g ** max(n + 1 - N_EXC, 0)
                assert np.sqrt(_v(L, x)) <= bound * np.sqrt(_v(L, x0)) * (1.0 + 1e-9)


def test_a_set_below_the_frozen_floor_is_rejected_and_its_schedule_diverges() -> None:
    # a set reaching below the frozen floor must fail whatever the rate: the schedule that
    # simply stays there (rate 0) is unstable
    hi = PRIOR[1]

    def lower(m: float) -> float:
        return 0.6 * frozen_floor(MODEL, FB, m, LEVELS)

    bad = certify_loop(MODEL, FB, "beta", LEVELS[0], PRIOR, lower, UPPER, n_verify=11)
    assert bad.worst_gain >= 1.0
    A = _A("beta", hi, lower(hi))
    assert np.max(np.abs(np.linalg.eigvals(A))) > 1.0


def test_over_scheduling_a_light_load_far_is_rejected() -> None:
    # on the stand-in, a 0.05 kg load scheduled at 0.5 kg is frozen-unstable: the upper end
    # of S matters too, and the certificate refuses it
    assert np.max(np.abs(np.linalg.eigvals(_A("alpha", 0.05, 0.5)))) > 1.0
    bad = certify_loop(MODEL, FB, "alpha", LEVELS[0], (0.05, 0.35), lambda m: m, 0.5, n_verify=11)
    assert bad.worst_gain >= 1.0


def test_the_frozen_floor_is_the_edge_of_frozen_stability() -> None:
    m = PRIOR[1]
    s = frozen_floor(MODEL, FB, m, LEVELS, tol_kg=1e-5)
    assert 0.0 < s < m
    rho = [
        np.max(np.abs(np.linalg.eigvals(_A(ax, m, v))))
        for ax in ("alpha", "beta")
        for v in (s - 2e-5, s + 2e-5)
    ]
    assert max(rho[0], rho[2]) >= 1.0 > max(rho[1], rho[3])


def test_inputs_are_validated() -> None:
    with pytest.raises(ValueError, match="under_share"):
        scheduled_floor(MODEL, FB, 0.2, 1.0, LEVELS)
    with pytest.raises(ValueError, match="min_ratio"):
        scheduled_floor(MODEL, FB, 0.2, 0.5, LEVELS, min_ratio=1.0)
    with pytest.raises(ValueError, match="upper_kg"):
        certify_loop(MODEL, FB, "alpha", 1.1, PRIOR, lambda m: m, PRIOR[1])
    with pytest.raises(ValueError, match="decay"):
        certify_loop(MODEL, FB, "alpha", 1.1, PRIOR, lambda m: m, UPPER, decay=1.0)
