"""Valve rate limits from pressure-step data, against synthetic valves whose law is known.

The synthetic chamber is driven fully open (valve command ±1) towards a step target and
integrated finely (1 kHz, RK4-free explicit steps at 0.1 ms) with a known rate law, then sampled
at 50 Hz with the twin's sensor noise (2 mbar) and 12-bit / 10 bar quantisation. Two laws:

* a first-order loop with a constant rate limit (a valve that saturates at a fixed flow);
* the ISO 6358 sonic/subsonic law :math:`\\dot p = c (p + p_{atm}) \\varphi(p_{atm}/(p+p_{atm}))`
  (venting) and :math:`\\dot p = c_f p_s \\varphi((p+p_{atm})/p_s)` (filling).

Tolerances: the estimator fits a line, so on the sonic law it is as good as the best line
through the true curve over the measured levels (computed here densely) plus the noise of the
rates: a 50 Hz secant of quantised pressures has σ ≈ √2·(2 mbar ⊕ 0.7 mbar)/20 ms ≈ 0.15 bar/s
per sample; with ≥ 30 samples a line's standard error is ≤ 0.06 bar/s, so 4σ = 0.25 bar/s.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from softarm.model.valve_rates import RateLine, ValveRates
from softarm.sysid.valve_rates import estimate_valve_rates, fully_open_samples

P_ATM = 1.01325
B = 0.35  # critical ratio
DT = 0.02
NOISE_TOL = 0.25  # bar/s, module docstring


def phi(x: np.ndarray | float) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    r = np.clip((x - B) / (1 - B), 0.0, 1.0)
    return np.where(x <= B, 1.0, np.sqrt(1.0 - r * r))


def sonic_vent(p: np.ndarray | float, c: float = 2.0) -> np.ndarray:
    pa = np.asarray(p, dtype=float) + P_ATM
    return c * pa * phi(P_ATM / pa)


def sonic_fill(p: np.ndarray | float, c: float = 3.0, ps: float = 6.0) -> np.ndarray:
    return c * ps * phi((np.asarray(p, dtype=float) + P_ATM) / ps)


def chamber_steps(fill, vent, lo=0.5, hi=2.9, cycles=6, hold=40, gains=(1.0, 1.0, 1.0), seed=0):
    """50 Hz (p, valve command) of three chambers stepping between lo and hi (bar gauge).

    Inside each 20 ms sample the chamber runs 200 substeps of 0.1 ms: a proportional loop whose
    command saturates at ±1 (gain 40/bar), and the pressure moving at command × rate law.
    """
    rng = np.random.default_rng(seed)
    targets = np.concatenate([np.full(hold, lo)] + [np.repeat([hi, lo], hold)] * cycles)
    p = np.full(3, lo)
    P, V = [p.copy()], [np.zeros(3)]
    h = 1e-4
    for tgt in targets:
        acc = np.zeros(3)
        for _ in range(200):
            u = np.clip(40.0 * (tgt - p), -1.0, 1.0)
            g = np.asarray(gains)
            rate = np.where(u > 0, u * g * fill(p), u * g * vent(p))
            p = p + h * rate
            acc += u
        V.append(acc / 200)
        meas = p + rng.normal(0.0, 0.002, 3)
        P.append(np.round(meas / (10 / 4096)) * (10 / 4096))  # 12 bit over 10 bar
    return np.array(P), np.array(V)


def best_line_error(f, lo: float, hi: float) -> float:
    """Max deviation of the least-squares line through f over [lo, hi] (dense)."""
    x = np.linspace(lo, hi, 400)
    y = f(x)
    c = np.polyfit(x, y, 1)
    return float(np.max(np.abs(np.polyval(c, x) - y)))


PRIOR = ValveRates.stated(8.0, 4.0)


def test_a_constant_rate_limit_is_recovered_with_no_slope() -> None:
    def const_fill(p):
        return np.full_like(np.asarray(p, float), 12.0)

    def const_vent(p):
        return np.full_like(np.asarray(p, float), 5.0)

    P, V = chamber_steps(const_fill, const_vent)
    vr = estimate_valve_rates(P, V, DT, PRIOR)
    lv = np.tile(np.linspace(0.8, 2.6, 5), (3, 1))
    assert np.max(np.abs(vr.rates("fill", lv) - 12.0)) < NOISE_TOL * 2  # fewer fill samples
    assert np.max(np.abs(vr.rates("vent", lv) - 5.0)) < NOISE_TOL
    assert all(line.source == "identified" for line in (*vr.fill, *vr.vent))


def test_the_sonic_law_is_tracked_over_the_measured_levels() -> None:
    P, V = chamber_steps(sonic_fill, sonic_vent)
    vr = estimate_valve_rates(P, V, DT, PRIOR)
    for d, law in (("vent", sonic_vent), ("fill", sonic_fill)):
        for line in vr.lines(d):
            lo, hi = line.levels_bar
            assert hi - lo > 1.0, (d, line.levels_bar)  # the steps cover most of the range
            x = np.linspace(lo, hi, 50)
            err = np.max(np.abs(line(x) - law(x)))
            assert err <= best_line_error(law, lo, hi) + NOISE_TOL, (d, err)
    # the level dependence is real and seen: venting at 2.5 bar is faster than at 1.0 bar by
    # the choked law's factor (3.51/2.01 = 1.75), within the tolerances above
    v = vr.vent[0]
    ratio = float(v(2.5) / v(1.0))
    assert ratio == pytest.approx(float(sonic_vent(2.5) / sonic_vent(1.0)), abs=0.08)


def test_a_weaker_valve_is_seen_on_its_own_bellows() -> None:
    P, V = chamber_steps(sonic_fill, sonic_vent, gains=(1.0, 0.7, 1.0))
    vr = estimate_valve_rates(P, V, DT, PRIOR)
    lv = np.tile([1.2, 2.0], (3, 1))
    r = vr.rates("vent", lv)
    assert r[1] / r[0] == pytest.approx([0.7, 0.7], abs=0.05)
    assert r[2] / r[0] == pytest.approx([1.0, 1.0], abs=0.05)


def test_samples_that_never_saturate_leave_the_prior() -> None:
    P, V = chamber_steps(sonic_fill, sonic_vent)
    V = 0.5 * V  # the loop never saturated: nothing measures the capacity
    vr = estimate_valve_rates(P, V, DT, PRIOR)
    assert vr.fill == PRIOR.fill and vr.vent == PRIOR.vent
    assert not vr.identified
    assert all(len(x) == 0 for x, _ in fully_open_samples(P, V, DT)["vent"])


def test_the_first_interval_of_an_opening_is_not_counted() -> None:
    P, V = chamber_steps(sonic_fill, sonic_vent)
    samples = fully_open_samples(P, V, DT)
    n_open = int(np.sum((V[1:, 0] <= -0.999) & (V[:-1, 0] <= -0.999)))
    assert len(samples["vent"][0][0]) <= n_open


def test_save_and_load_round_trip(tmp_path) -> None:
    P, V = chamber_steps(sonic_fill, sonic_vent)
    vr = estimate_valve_rates(P, V, DT, PRIOR, metadata={"experiment": "synthetic"})
    f = tmp_path / "valve_rates.json"
    vr.save(f)
    back = ValveRates.load(f)
    assert back.fill == vr.fill and back.vent == vr.vent
    assert back.metadata["experiment"] == "synthetic"
    PRIOR.save(f)  # unbounded levels are stored as null, not as Infinity
    assert "Infinity" not in f.read_text() and ValveRates.load(f).vent == PRIOR.vent


def test_bad_files_and_inputs_are_named(tmp_path) -> None:
    f = tmp_path / "v.json"
    f.write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="format"):
        ValveRates.load(f)
    with pytest.raises(ValueError, match="shape"):
        fully_open_samples(np.zeros((5, 2)), np.zeros((5, 2)), DT)
    with pytest.raises(ValueError, match="r0_bar_s"):
        RateLine(0.0)
    with pytest.raises(ValueError, match="r0_bar_s"):
        RateLine(math.nan)


def test_rates_outside_the_measured_levels_extrapolate_the_line_with_a_floor() -> None:
    line = RateLine(5.0, 1.0, 1.5, (1.0, 2.5), "identified", 50)
    assert float(line(3.0)) == pytest.approx(6.5)  # linear beyond the range (the choked law)
    assert float(line(0.2)) == pytest.approx(3.7)
    assert float(line(-10.0)) == pytest.approx(0.5 * 4.5)  # never below half the edge value
