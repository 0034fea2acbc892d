"""Identified, level-dependent valve rates in the constrained update's rate rows.

With :class:`~softarm.model.valve_rates.ValveRates` the fill/vent bound of bellows X over
[k, k+1] is its line at the mean level of trial j's actuation at k and k+1. Checked: the stated
constants as a ValveRates give bit-identical rows; the identified lines give exactly those
per-bellows bounds; the QP's predicted actuation respects each bellows' own level-dependent
limit (the rows are sufficient, as for constants) and is different from the constant solution.
"""

from __future__ import annotations

import numpy as np
from tests.ilc.test_ilc_constrained import AXES, DT, N, loops, problem

from softarm.ilc.constrained import (
    ActuationLimits,
    ConstrainedNormOptimalILC,
    bellows_above_pbar,
)
from softarm.ilc.constrained_rows import constraint_rows
from softarm.model.valve_rates import RateLine, ValveRates

PBAR = np.full(N, 1.0)


def _identified() -> ValveRates:
    # venting faster at higher level (choked), bellows B 30 % weaker; filling constant
    v = RateLine(3.0, 1.5, 1.5, (1.0, 2.5), "identified", 50)
    vb = RateLine(2.1, 1.05, 1.5, (1.0, 2.5), "identified", 50)
    f = RateLine(6.0, 0.0, 1.5, (1.0, 2.5), "identified", 50)
    return ValveRates((f, f, f), (v, vb, v))


def test_stated_rates_as_valve_rates_give_the_same_rows() -> None:
    _, _, dp, _ = problem(1)
    a = ActuationLimits(PBAR, 2.5, 1.5, 2.0, 0.0, DT, 5.0)
    b = ActuationLimits(PBAR, 2.5, 1.5, None, 0.0, DT, None, ValveRates.stated(5.0, 2.0))
    ra, rb = constraint_rows(a, dp, AXES), constraint_rows(b, dp, AXES)
    assert (ra.R_p != rb.R_p).nnz == 0
    assert np.array_equal(ra.hi, rb.hi) and np.array_equal(ra.lo, rb.lo)


def test_bounds_are_each_bellows_line_at_its_mean_level() -> None:
    _, _, dp, _ = problem(1)
    vr = _identified()
    lim = ActuationLimits(PBAR, 2.5, 1.5, None, 0.0, DT, None, vr)
    rise, fall = lim.bellows_rate_bounds(dp)
    level = PBAR + bellows_above_pbar(dp["alpha"], dp["beta"])
    mid = 0.5 * (level[:, 1:] + level[:, :-1])
    for x in range(3):
        assert np.allclose(fall[x], vr.vent[x](mid[x]) * DT)
        assert np.allclose(rise[x], vr.fill[x](mid[x]) * DT)
    assert np.min(fall[1] / fall[0]) < 0.71  # B's own, weaker valve


def test_the_update_respects_each_bellows_level_dependent_limit() -> None:
    lp = loops()
    u, e, dp, w = problem(2)
    vr = _identified()
    lim = ActuationLimits(PBAR, 2.5, 1.5, None, 0.0, DT, None, vr)
    c = ConstrainedNormOptimalILC(lp, lim, "piqp", tol=1e-10)
    st = c.update(u, e, dp, w)
    assert st.active
    pred = c.predict(dp, {a: st.corrections[a] - u[a] for a in AXES})
    f = bellows_above_pbar(pred["alpha"], pred["beta"])
    level = PBAR + f
    mid = 0.5 * (level[:, 1:] + level[:, :-1])
    rise = np.diff(f, axis=1)
    # the rows hold at trial j's levels; the predicted levels differ from them, so the margin
    # is the line's slope × the level change: |r1| dt·|Δlevel| ≤ 1.5·0.02·(largest change)
    slack = 1.5 * DT * float(np.max(np.abs(f - bellows_above_pbar(dp["alpha"], dp["beta"]))))
    for x in range(3):
        assert np.max(-rise[x] - vr.vent[x](mid[x]) * DT) <= slack + 1e-8
        assert np.max(rise[x] - vr.fill[x](mid[x]) * DT) <= 1e-8  # flat line: exact
    # the same problem with one constant venting limit at the strong valve's mean gives another
    # update: the level dependence and bellows B's weakness change the answer
    const = ActuationLimits(PBAR, 2.5, 1.5, 3.0, 0.0, DT, 6.0)
    other = ConstrainedNormOptimalILC(lp, const, "piqp", tol=1e-10).update(u, e, dp, w)
    diff = max(np.max(np.abs(other.corrections[a] - st.corrections[a])) for a in AXES)
    assert diff > 1e-4
