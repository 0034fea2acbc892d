"""Stepped-sine estimator: exactness, sign conventions, distortion, noise statistics, ZOH."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.model.discretize import discrete_frf, zoh
from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.estimator import correlate, sine_fit

FS = 200.0
J = 0.01
# Well damped plant (zeta ~ 0.7): slowest decay rate d/(2J) = 10 1/s.
DAMPED = AxisParams(eta=0.5, T=0.03, d=0.2, k=2.0)


def _sines(f: float, n_periods: int, amp: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    n_p = round(FS / f)
    t = np.arange(n_periods * n_p) / FS
    return t, amp * np.sin(2 * np.pi * f * t)


def _gd(p: AxisParams, f: float) -> complex:
    return complex(discrete_frf(*zoh(*lti.state_space(p, J), 1 / FS), f, 1 / FS))


@pytest.mark.parametrize("f", [0.5, 2.0, 5.0, 10.0, 20.0])
def test_noise_free_discrete_plant_is_exact(f: float) -> None:
    # 40 decay times of settling leaves e^-40 ~ 4e-18 of the transient: only round-off remains.
    n_settle = int(np.ceil(40 * f / 10.0))
    t, u = _sines(f, n_settle + 6)
    y = lti.simulate_zoh(DAMPED, J, u, 1 / FS)
    g_true = _gd(DAMPED, f)
    for est in (
        correlate(u, y, FS, f, n_discard_periods=n_settle),
        sine_fit(t, u, y, f, n_discard_periods=n_settle),
    ):
        assert abs(est.G - g_true) / abs(g_true) < 1e-8
        assert est.n_periods == 6
        assert not est.diagnostics.drift_flag


@pytest.mark.parametrize("n_delay", [1, 3, 7])
def test_pure_sample_delay_gives_negative_phase(n_delay: int) -> None:
    f = 5.0
    _, u = _sines(f, 8)
    y = np.concatenate([np.zeros(n_delay), u[:-n_delay]])
    est = correlate(u, y, FS, f, n_discard_periods=1)
    expected = np.exp(-1j * 2 * np.pi * f * n_delay / FS)
    assert abs(est.G - expected) < 1e-12
    assert np.angle(est.G) == pytest.approx(-2 * np.pi * f * n_delay / FS, abs=1e-12)


@pytest.mark.parametrize("f", [0.4, 2.0, 8.0])
def test_first_order_lag_phase_is_minus_atan(f: float) -> None:
    tau = 0.05
    w = 2 * np.pi * f
    t, u = _sines(f, 6)
    # Exact continuous steady-state response of 1/(tau s + 1) to sin(w t), sampled.
    y = np.sin(w * t - np.arctan(w * tau)) / np.hypot(1.0, w * tau)
    est = correlate(u, y, FS, f)
    assert np.angle(est.G) == pytest.approx(-np.arctan(w * tau), abs=1e-12)
    assert abs(est.G) == pytest.approx(1 / np.hypot(1, w * tau), rel=1e-12)
    # Same on jittered, non-uniform time stamps with the least-squares sine fit.
    rng = np.random.default_rng(1)
    tj = np.sort(t + rng.uniform(0, 0.4 / FS, t.size))
    uj = np.sin(w * tj)
    yj = np.sin(w * tj - np.arctan(w * tau)) / np.hypot(1.0, w * tau)
    est2 = sine_fit(tj, uj, yj, f)
    assert np.angle(est2.G) == pytest.approx(-np.arctan(w * tau), abs=1e-10)


def test_offset_and_quadratic_distortion_rejected_and_reported() -> None:
    f, amp, g, c, offset = 4.0, 0.3, 0.8 * np.exp(-0.7j), 0.5, 0.123
    w = 2 * np.pi * f
    t, u = _sines(f, 6, amp)
    lin = amp * abs(g) * np.sin(w * t + np.angle(g))
    y = offset + lin + c * lin**2
    est = correlate(u, y, FS, f)
    # Over whole periods the DC and 2w terms are orthogonal to e^{-iwt}: exact up to round-off.
    assert abs(est.G - g) < 1e-12
    # (A sin)^2 = A^2/2 (1 - cos 2wt): 2w amplitude c A^2 / 2 over fundamental A => c A / 2.
    assert est.diagnostics.harmonic_2 == pytest.approx(c * amp * abs(g) / 2, rel=1e-10)
    assert est.diagnostics.harmonic_3 < 1e-12
    assert est.diagnostics.dc_offset_out == pytest.approx(offset + c * (amp * abs(g)) ** 2 / 2)
    assert est.diagnostics.snr_db == np.inf
    est_fit = sine_fit(t, u, y, f)
    assert abs(est_fit.G - g) < 1e-10
    assert est_fit.diagnostics.harmonic_2 == pytest.approx(c * amp * abs(g) / 2, rel=1e-8)


@pytest.mark.parametrize("method", ["correlate", "sine_fit"])
def test_white_noise_error_and_variance_statistics(method: str) -> None:
    rng = np.random.default_rng(2024)
    f, amp, sigma, n_periods = 5.0, 0.2, 0.01, 6
    g = 0.7 * np.exp(-1.1j)
    w = 2 * np.pi * f
    t, u = _sines(f, n_periods, amp)
    clean = amp * abs(g) * np.sin(w * t + np.angle(g))
    runs = 400
    err2 = np.empty(runs)
    var_hat = np.empty(runs)
    for r in range(runs):
        y = clean + sigma * rng.standard_normal(t.size)
        est = correlate(u, y, FS, f) if method == "correlate" else sine_fit(t, u, y, f)
        err2[r] = abs(est.G - g) ** 2
        var_hat[r] = est.var
    n = t.size
    rms_theory = 2 * sigma / (amp * np.sqrt(n))
    # |error|^2 of a circular complex Gaussian is exponential: the mean of `runs` values has a
    # relative std of 1/sqrt(runs) = 5 %, so the RMS has 2.5 %; +-10 % is 4 standard errors.
    assert np.sqrt(err2.mean()) == pytest.approx(rms_theory, rel=0.10)
    # Each variance estimate is chi^2 with 2(P-1) = 10 dof / 10: relative std 1/sqrt(P-1) = 45 %;
    # the mean of 400 has 2.2 %, so +-20 % is 9 standard errors.
    assert var_hat.mean() == pytest.approx(rms_theory**2, rel=0.20)
    assert var_hat.mean() == pytest.approx(err2.mean(), rel=0.20)


def test_zoh_correction_recovers_continuous_response() -> None:
    for f in (0.5, 2.0, 5.0, 10.0):
        n_settle = int(np.ceil(40 * f / 10.0))
        _, u = _sines(f, n_settle + 6)
        y = lti.simulate_zoh(DAMPED, J, u, 1 / FS)
        g_c = complex(lti.frf(DAMPED, J, 2j * np.pi * f))
        raw = correlate(u, y, FS, f, n_discard_periods=n_settle)
        cor = correlate(u, y, FS, f, n_discard_periods=n_settle, zoh_rate_hz=FS)
        err_raw = abs(raw.G - g_c) / abs(g_c)
        err_cor = abs(cor.G - g_c) / abs(g_c)
        # Uncorrected: the half-sample delay, |1 - e^{-i w Ts/2} sinc| ~ w Ts / 2 to first order.
        assert err_raw == pytest.approx(np.pi * f / FS, rel=0.05)
        # Corrected: only the hold's images at f + j fs (j != 0) alias onto f. The sampled output
        # is sum_j G(f + j fs) H(f + j fs) U, so by the triangle inequality the relative error is
        # at most sum_{j != 0} |G H|(f + j fs) / |G H|(f) (tail beyond |j| = 200 is < 1e-12).
        fj = f + FS * np.concatenate([np.arange(-200, 0), np.arange(1, 201)])
        gain = np.abs(lti.frf(DAMPED, J, 2j * np.pi * fj)) * np.abs(np.sinc(fj / FS))
        bound = gain.sum() / (abs(g_c) * abs(np.sinc(f / FS)))
        assert err_cor <= bound * (1 + 1e-6) + 1e-12
        assert err_cor < 2e-5


def test_known_delay_is_removed() -> None:
    f, n_delay = 2.0, 4
    _, u = _sines(f, 6)
    y = np.concatenate([np.zeros(n_delay), u[:-n_delay]])
    est = correlate(u, y, FS, f, n_discard_periods=1, delay_s=n_delay / FS)
    assert abs(est.G - 1.0) < 1e-12


def test_non_integer_period_is_refused_by_correlate() -> None:
    with pytest.raises(ValueError, match="sine_fit"):
        correlate(np.zeros(100), np.zeros(100), FS, 3.0)
