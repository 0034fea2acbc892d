"""Crossover from the margins of the sampled loop over the (p̄, m) grid, and the stability table."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.control.closed_loop import realised_closed_loop, stability_grid
from softarm.control.feedback import FeedbackConfig
from softarm.control.margins import (
    crossover_for_grid_margins,
    grid_margins,
    loop_margins,
    mass_schedule_tolerance,
)
from softarm.control.tuning import kappa_from_crossover

MODEL = StandInModel()
BASE = FeedbackConfig(dp_limit_bar=1.5)
MASSES = [0.0, 0.1, 0.2, 0.3]


def _rule(delay: int, **kw: float) -> float:
    """The grid rule at 45° / 6 dB over MASSES."""
    return crossover_for_grid_margins(
        MODEL,
        BASE,
        phase_margin_deg=45.0,
        gain_margin_db=6.0,
        masses_kg=MASSES,
        delay_samples=delay,
        **kw,
    )


def _at(w: float) -> FeedbackConfig:
    ka, kb = kappa_from_crossover(MODEL, w)
    return replace(BASE, kappa_alpha=ka, kappa_beta=kb)


@pytest.mark.parametrize("w", [10.0, 20.0])
@pytest.mark.parametrize("delay", [0, 1])
def test_fast_margins_equal_python_control(w: float, delay: int) -> None:
    # Same loop, same 600 frequencies; python-control interpolates the crossings of the same
    # frequency response, so the two agree to the interpolation error (≤ 0.05°, ≤ 0.05 dB).
    fb = _at(w)
    for row in stability_grid(MODEL, fb, [1.0, 1.2], [0.0, 0.3], delay):
        rho, pm, gm_db = loop_margins(MODEL, fb, row.axis, row.pbar_bar, row.mass_kg, delay)
        assert rho == pytest.approx(row.max_pole_abs, abs=1e-12)
        assert pm == pytest.approx(row.phase_margin_deg, abs=0.05)
        assert gm_db == pytest.approx(20 * math.log10(row.gain_margin), abs=0.05)


@pytest.mark.parametrize("delay", [0, 1])
def test_grid_crossover_is_the_largest_keeping_both_margins(delay: int) -> None:
    w = _rule(delay)
    stable, pm, gm = grid_margins(MODEL, _at(w), MASSES, delay)
    assert stable and pm >= 45.0 and gm >= 6.0
    # 1 % more crossover breaks one of them (the bisection stops at 1e-4 relative)
    stable, pm, gm = grid_margins(MODEL, _at(1.01 * w), MASSES, delay)
    assert not (stable and pm >= 45.0 and gm >= 6.0)
    # the reported table of the chosen design agrees
    rows = stability_grid(MODEL, _at(w), None, MASSES, delay)
    assert min(r.phase_margin_deg for r in rows) >= 45.0 - 0.05
    assert 20 * math.log10(min(r.gain_margin for r in rows)) >= 6.0 - 0.05


def test_one_sample_of_delay_lowers_the_admissible_crossover() -> None:
    # A delay costs phase ω·dt at every ω: the admissible ω_c must fall.
    w0, w1 = _rule(0), _rule(1)
    assert w1 < 0.9 * w0


def test_the_table_flags_an_unstable_design() -> None:
    # ω_c = 60 rad/s with one sample of delay: ω_c·dt = 69° of delay phase on top of the
    # integrator's 90° and the lags, beyond 180° → the sampled loop is unstable.
    rows = stability_grid(MODEL, _at(60.0), None, MASSES, 1)
    assert not all(r.stable for r in rows)
    assert all(r.max_pole_abs > 1.0 for r in rows if not r.stable)
    stable, _, gm = grid_margins(MODEL, _at(60.0), MASSES, 1)
    assert not stable and gm < 0.0
    # and the rule never returns such a design: it falls back to the search's lower end
    w = _rule(1, crossover_min_rad_s=60.0, crossover_max_rad_s=80.0)
    assert w == 60.0


def test_delay_margin_predicts_the_delay_that_destabilises() -> None:
    # φ_m/ω_gc is the extra delay at which the loop reaches −180° at crossover: whole samples
    # below it keep the loop stable, whole samples a sample beyond it make it unstable.
    fb = _at(20.0)
    row = stability_grid(MODEL, fb, [1.1], [0.2], 0)[0]
    n = row.delay_margin_s / fb.dt_s
    assert 1.0 < n < 20.0
    below = realised_closed_loop(MODEL, fb, "alpha", 1.1, 0.2, math.floor(n) - 1)
    beyond = realised_closed_loop(MODEL, fb, "alpha", 1.1, 0.2, math.ceil(n) + 1)
    assert below.max_pole_abs() < 1.0 < beyond.max_pole_abs()


def test_mass_schedule_tolerance_is_the_stability_edge() -> None:
    fb = _at(10.0)
    under, over = mass_schedule_tolerance(MODEL, fb, "beta", 1.1, 0.2, 1)
    assert 0.0 < under < 0.2 and 0.0 < over < 0.5

    def rho(m_hat: float) -> float:
        return realised_closed_loop(
            MODEL, fb, "beta", 1.1, 0.2, 1, controller_mass_kg=m_hat
        ).max_pole_abs()

    assert rho(0.2 - under) < 1.0 < rho(0.2 - under - 2e-4)
    assert rho(0.2 + over) < 1.0 < rho(0.2 + over + 2e-4)
    # a higher crossover tolerates less mis-scheduling (the price of bandwidth)
    _, o2 = mass_schedule_tolerance(MODEL, _at(20.0), "beta", 1.1, 0.2, 1)
    assert o2 < over


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"phase_margin_deg": 95.0}, "phase_margin_deg"),
        ({"gain_margin_db": -1.0}, "gain_margin_db"),
        ({"crossover_min_rad_s": 0.0}, "crossover_min_rad_s"),
    ],
)
def test_bad_targets_name_the_field(kw: dict[str, float], field: str) -> None:
    args: dict[str, float] = {"phase_margin_deg": 45.0, "gain_margin_db": 6.0}
    args.update(kw)
    with pytest.raises(ValueError, match=field):
        crossover_for_grid_margins(MODEL, BASE, masses_kg=MASSES, delay_samples=1, **args)


def test_delay_margin_column_in_the_table() -> None:
    from softarm.control.closed_loop import stability_table

    rows = stability_grid(MODEL, _at(10.0), [1.0], [0.0], 1)
    table = stability_table(rows)
    expect = [np.radians(r.phase_margin_deg) / r.gain_crossover_rad_s for r in rows]
    np.testing.assert_allclose(table["delay_margin_s"], expect, rtol=1e-12)


def test_the_config_rule_reaches_the_stack_and_a_delay_lowers_it() -> None:
    # control.crossover_rule=grid_margins: the stack's ω_c is the rule's over the stability
    # table's grid (loads of mass_grid_kg, the latency rounded up); with the 0.1 s transport
    # delay of a held-out arm the same margins allow a much lower crossover.
    from softarm.config import load_stack_config
    from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
    from softarm.tasks import track_experiment as te

    ax = AxisModel(
        eta=ParamPolynomial((8.0,)),
        T=ParamPolynomial((0.0032,)),
        d=ParamPolynomial((0.15,)),
        k=ParamPolynomial((1.0, 9.0)),
    )
    model = LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)
    cfg = load_stack_config(overrides=["control.crossover_rule=grid_margins"])
    w = te.crossover_rad_s(cfg, model)
    expect = crossover_for_grid_margins(
        model,
        te.feedback_config(load_stack_config(), model),
        phase_margin_deg=cfg.control.grid_phase_margin_deg,
        gain_margin_db=cfg.control.grid_gain_margin_db,
        masses_kg=te.mass_grid_kg(cfg),
        delay_samples=te.delay_samples(cfg, model),
    )
    assert w == pytest.approx(expect, rel=1e-9)
    assert w > 10.0  # above the phase-margin rule's cap on this lag-free arm
    assert te.crossover_rad_s(cfg, model) == w  # cached for the same model object
    slow = replace(model, transport_delay_s=0.1)
    assert te.crossover_rad_s(cfg, slow) < 0.5 * w
