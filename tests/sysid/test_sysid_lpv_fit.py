"""LPV polynomials: recovery, degree by cross-validation, positivity, held-out prediction."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.model.params import AxisParams
from softarm.sysid.fit import AxisFit
from softarm.sysid.lpv_fit import fit_lpv, fit_polynomial

PBAR = np.array([0.5, 1.0, 1.5, 2.0, 2.5])
# Ascending powers of pbar [bar].
TRUTH = {
    "eta": (0.3, 0.1, 0.0),
    "T": (0.04, 0.0, 0.0),
    "d": (0.01, 0.004, 0.002),
    "k": (0.2, 0.8, 0.0),
}
DEGREE = {"eta": 1, "T": 0, "d": 2, "k": 1}


def _value(name: str, p: float) -> float:
    return float(np.polynomial.polynomial.polyval(p, TRUTH[name]))


def _fits(rel_sd: float, seed: int, levels: np.ndarray = PBAR) -> dict[float, AxisFit]:
    rng = np.random.default_rng(seed)
    out = {}
    for p in levels:
        true = np.array([_value(n, p) for n in ("eta", "T", "d", "k")])
        sd = rel_sd * true
        est = true + sd * rng.standard_normal(4)
        cov = np.diag(sd**2)
        out[float(p)] = AxisFit(AxisParams(*est), cov, cov / np.outer(est, est), 0.0, 1, 0.01)
    return out


def test_noise_free_polynomials_recovered_with_right_degree() -> None:
    fits = _fits(1e-3, 0)
    exact = {
        p: AxisFit(
            AxisParams(*[_value(n, p) for n in ("eta", "T", "d", "k")]),
            f.cov,
            f.cov_log,
            0,
            1,
            0.01,
        )
        for p, f in fits.items()
    }
    model, polys = fit_lpv({"alpha": exact, "beta": exact}, 0.2, 0.3)
    for name, deg in DEGREE.items():
        assert polys["alpha"][name].degree == deg
        got = np.zeros(3)
        got[: deg + 1] = polys["alpha"][name].coeffs
        np.testing.assert_allclose(got, TRUTH[name], rtol=1e-9, atol=1e-12)
    assert model.pbar_range_bar == (0.5, 2.5)
    assert model.metadata["identification"]["alpha"]["degrees"] == DEGREE


def test_cross_validation_picks_the_right_degree() -> None:
    # 200 seeds, 2 % noise. Measured selection rates: quadratic 100 %, linear 94 %, constant 90 %.
    # The binomial standard error of a rate near 0.9 over 200 trials is 2.1 %, so the bounds
    # below sit > 4 SE under the measured rates: they fail only if the rule really gets worse.
    counts = {0: np.zeros(3), 1: np.zeros(3), 2: np.zeros(3)}
    truths = {0: (2.0, 0.0, 0.0), 1: (1.0, 0.5, 0.0), 2: (1.0, 0.5, 0.3)}
    for seed in range(200):
        rng = np.random.default_rng(seed)
        sd = 0.02 * np.ones(PBAR.size)
        for deg, c in truths.items():
            y = np.polynomial.polynomial.polyval(PBAR, c) + sd * rng.standard_normal(PBAR.size)
            counts[deg][fit_polynomial(PBAR, y, sd**2).degree] += 1
    assert counts[2][2] == 200
    assert counts[1][1] >= 0.85 * 200
    assert counts[0][0] >= 0.80 * 200


def test_positivity_fallback_is_recorded() -> None:
    # Saturating data, extrapolated down to pbar = 0: the quadratic (best CV) and the line both go
    # negative near 0 bar, so the fit must fall back to a constant and say so twice.
    y = np.array([0.05, 0.3, 0.5, 0.6, 0.62])
    fit = fit_polynomial(PBAR, y, np.full(5, 1e-4), name="alpha.k", pbar_range_bar=(0.0, 3.0))
    assert fit.cv_scores[2] < fit.cv_scores[1] < fit.cv_scores[0]
    assert fit.degree == 0
    assert len(fit.warnings) == 2 and all("falling back" in w for w in fit.warnings)
    assert "alpha.k" in fit.warnings[0]


def test_negative_data_raise() -> None:
    with pytest.raises(ValueError, match="positive"):
        fit_polynomial(PBAR, -np.ones(5), np.ones(5))


def test_held_out_prediction_within_three_sigma() -> None:
    worst = 0.0
    for seed in range(5):
        for held in (1.0, 1.5, 2.0):
            fits = _fits(0.02, 100 + seed)
            train = {p: f for p, f in fits.items() if p != held}
            model, _ = fit_lpv({"alpha": train, "beta": train}, 0.2, 0.3, pbar_range_bar=(0.5, 2.5))
            pred = model.axis_params("alpha", held)
            sd = model.param_std("alpha", held)
            meas = fits[held]
            for i, n in enumerate(("eta", "T", "d", "k")):
                z = abs(getattr(pred, n) - getattr(meas.params, n)) / np.hypot(
                    getattr(sd, n), np.sqrt(meas.cov[i, i])
                )
                worst = max(worst, z)
    # 60 standardised errors: if calibrated, P(max |z| > 3) = 1 - 0.9973^60 = 15 %; the Birge
    # factor only inflates sigma. The bound is the brief's 3 sigma for every prediction.
    assert worst < 3.0, worst
