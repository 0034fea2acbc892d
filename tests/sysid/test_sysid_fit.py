"""Third-order fit, J fixed: exactness, Monte-Carlo bias and coverage, overdamped case."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.estimator import Diagnostics, FrequencyPoint
from softarm.sysid.fit import fit_axis

J = 0.0045  # (m + M/4) R0^2 with M = 0.2 kg, R0 = 0.3 m, m = 0
TRUE = AxisParams(eta=0.5, T=0.03, d=0.02, k=1.0)  # zeta ~ 0.15, f_n ~ 2.4 Hz
FREQS = np.geomspace(0.3, 12.0, 20)
DIAG = Diagnostics(0.0, False, 0.0, 0.0, np.inf, 0.0, 0.0)


def _points(g: np.ndarray, var: np.ndarray) -> list[FrequencyPoint]:
    return [
        FrequencyPoint(float(f), complex(x), float(v), 6, DIAG)
        for f, x, v in zip(FREQS, g, var, strict=True)
    ]


@pytest.mark.parametrize(
    "p",
    [TRUE, AxisParams(0.8, 0.01, 0.005, 3.0), AxisParams(0.2, 0.1, 0.05, 0.3)],
)
def test_noise_free_fit_is_exact(p: AxisParams) -> None:
    g = lti.frf(p, J, 2j * np.pi * FREQS)
    fit = fit_axis(_points(g, (1e-2 * np.abs(g)) ** 2), J)
    got = np.array([fit.params.eta, fit.params.T, fit.params.d, fit.params.k])
    want = np.array([p.eta, p.T, p.d, p.k])
    np.testing.assert_allclose(got, want, rtol=1e-9)
    assert not fit.ambiguous
    assert fit.chi2 < 1e-12


def test_monte_carlo_bias_and_coverage() -> None:
    rng = np.random.default_rng(12345)
    g0 = lti.frf(TRUE, J, 2j * np.pi * FREQS)
    sd = 0.02 * np.abs(g0)  # 2 % complex noise per point, known variance
    want = np.array([TRUE.eta, TRUE.T, TRUE.d, TRUE.k])
    runs = 800
    est = np.empty((runs, 4))
    std = np.empty((runs, 4))
    gof = np.empty(runs)
    for r in range(runs):
        noise = (rng.standard_normal(FREQS.size) + 1j * rng.standard_normal(FREQS.size)) / np.sqrt(
            2
        )
        fit = fit_axis(_points(g0 + sd * noise, sd**2), J, n_sk=5)
        p = fit.params
        est[r] = [p.eta, p.T, p.d, p.k]
        std[r] = np.sqrt(np.diag(fit.cov))
        gof[r] = fit.gof
    spread = est.std(axis=0, ddof=1)
    # Bias: the mean of `runs` estimates has standard error spread/sqrt(runs). An exactly unbiased
    # estimator lands within 1 SE only 68 % of the time, so the test uses 3 SE (99.7 %); the
    # measured bias in SE units is asserted below 3 and reported by the assertion message.
    bias_se = np.abs(est.mean(axis=0) - want) / (spread / np.sqrt(runs))
    assert np.all(bias_se < 3.0), bias_se
    # The reported covariance matches the Monte-Carlo spread (10 %: the sample std of 800 runs
    # has 2.5 % relative standard error).
    np.testing.assert_allclose(std.mean(axis=0), spread, rtol=0.10)
    # 95 % interval coverage: with 800 runs the coverage estimate has standard error
    # sqrt(0.95 * 0.05 / 800) = 0.77 %, so [92 %, 98 %] is +-3.9 SE around 95 %: not flaky.
    cover = np.mean(np.abs(est - want) <= 1.959964 * std, axis=0)
    assert np.all((cover >= 0.92) & (cover <= 0.98)), cover
    # chi^2/dof with dof = 36 has mean 1 and std sqrt(2/36) = 0.24 per run; mean of 800: 0.008.
    assert gof.mean() == pytest.approx(1.0, abs=0.05)


def test_overdamped_is_flagged_and_resolved_by_prior() -> None:
    p = AxisParams(eta=0.5, T=0.03, d=0.3, k=1.0)  # d^2 > 4 k J: three real poles
    g = lti.frf(p, J, 2j * np.pi * FREQS)
    pts = _points(g, (1e-2 * np.abs(g)) ** 2)
    fit = fit_axis(pts, J)
    assert fit.ambiguous and len(fit.alternatives) == 2
    # Every alternative reproduces the same frequency response exactly.
    for alt in (fit.params, *fit.alternatives):
        np.testing.assert_allclose(lti.frf(alt, J, 2j * np.pi * FREQS), g, rtol=1e-9)
    # Without a prior the fastest pole is taken as the actuator lag; with it, the closest.
    assert fit.params.T == min(a.T for a in (fit.params, *fit.alternatives))
    fit2 = fit_axis(pts, J, prior_T=0.03)
    np.testing.assert_allclose(
        [fit2.params.T, fit2.params.d, fit2.params.k], [0.03, 0.3, 1.0], rtol=1e-9
    )


def test_fit_refuses_bad_inputs() -> None:
    g = lti.frf(TRUE, J, 2j * np.pi * FREQS)
    with pytest.raises(ValueError, match="inertia_kg_m2"):
        fit_axis(_points(g, np.ones(FREQS.size)), 0.0)
    with pytest.raises(ValueError, match="at least 3"):
        fit_axis(_points(g, np.ones(FREQS.size))[:2], J)
