"""The seed-spread statistics of the link benchmarks (benchmarks/seed_spread.py)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import seed_spread as ss


def test_band_of_twenty_seeds() -> None:
    b = ss.band([float(x) for x in range(20)][::-1])
    assert (b["n"], b["min"], b["max"], b["median"]) == (20, 0.0, 19.0, 9.5)
    assert b["p5"] == pytest.approx(0.95) and b["p95"] == pytest.approx(18.05)
    assert b["outside_probability"] == pytest.approx(2 / 21, abs=1e-4)
    assert ss.band([None, math.nan]) == {"n": 0}


def test_placement_inside_and_outside() -> None:
    vals = [1.0, 2.0, 3.0, 4.0]
    assert ss.placement(2.5, vals) == {
        "value": 2.5,
        "inside": True,
        "excess": 0.0,
        "rank_fraction": 0.5,
    }
    above = ss.placement(4.3, vals)
    assert not above["inside"] and above["excess"] == pytest.approx(0.3)
    assert above["rank_fraction"] == 1.0
    assert ss.placement(1.0, vals)["rank_fraction"] == 0.125  # a tie counts half


def test_shift_p_value_exact_count() -> None:
    # only the pair {10, 11} of the C(12, 2) = 66 picks has a mean >= 10.5
    assert ss.shift_p_value([10.0, 11.0], list(np.arange(10.0))) == pytest.approx(1 / 66)
    # the lowest pair: every pick is at least as high
    assert ss.shift_p_value([0.0, 1.0], list(np.arange(2.0, 12.0))) == 1.0
    with pytest.raises(ValueError, match="group"):
        ss.shift_p_value([], [1.0, 2.0])


def test_shift_p_value_is_calibrated_under_the_null() -> None:
    """Same distribution: P(p <= 6/66) = 6/66 exactly for a permutation test; 1000 draws give
    that share within 4 binomial standard deviations (sd 0.0091)."""
    rng = np.random.default_rng(7)
    ps = [ss.shift_p_value(x[:2], x[2:]) for x in rng.normal(size=(1000, 12))]
    share = np.mean(np.asarray(ps) <= 6 / 66 + 1e-9)
    assert abs(share - 6 / 66) < 4 * math.sqrt(6 / 66 * 60 / 66 / 1000)


def test_shift_p_value_monte_carlo_matches_exact(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    g, o = rng.normal(0.8, 1.0, 4), rng.normal(0.0, 1.0, 16)
    exact = ss.shift_p_value(g, o)  # C(20, 4) = 4845 picks
    monkeypatch.setattr(ss, "MAX_SUBSETS", 4000)
    estimate = ss.shift_p_value(g, o)
    assert abs(estimate - exact) < 4 * math.sqrt(exact * (1 - exact) / 4000) + 1e-9
