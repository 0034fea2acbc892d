"""The valve-step stage on the twin: the identified rates track the twin's valve capacity.

The twin's valve flow is ``C ρ0 p_up φ`` (ISO 6358) with ``C =
twin.pneumatics.sonic_conductance_dm3_s_bar``, so scaling C by 0.7 scales every fully-open flow,
and with it the bellows pressure rate, by 0.7. The stage never sees C (it only reads the 50 Hz
measurements); the test does, to know the truth. Tolerances from the spread over twin seeds
0-4 (measured): the vent ratio stayed within 0.692-0.707 at every level and bellows, the fill
ratio within 0.689-0.735 (filling also moves the arm's elongation, whose volume change does not
scale with C); the bounds are 2.5× and 1.4× those spreads around 0.7.
"""

from __future__ import annotations

import numpy as np
import pytest

from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.pipeline.valves import identify_valves, step_design
from softarm.sim.cell import TwinCell
from softarm.simconfig import load_config


def _model() -> LPVModel:
    """Any model holds the upright rest pose (0, 0) with Δp = 0 (no gravity torque there)."""

    def poly(v: float) -> ParamPolynomial:
        return ParamPolynomial((v,), None)

    ax = AxisModel(eta=poly(8.5), T=poly(0.01), d=poly(0.1), k=poly(1.0))
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)


LEVELS = np.tile([1.0, 1.5, 2.0, 2.5], (3, 1))  # bar: the levels the stack's bellows visit


def _identify(*overrides: str):  # type: ignore[no-untyped-def]
    sim = load_config(overrides=list(overrides))
    return identify_valves(sim.stack(), TwinCell(sim, seed=0), _model())


@pytest.fixture(scope="module")
def nominal_and_weak():  # type: ignore[no-untyped-def]
    return _identify(), _identify("twin.pneumatics.sonic_conductance_dm3_s_bar=0.7")


def test_minus_30_percent_valve_capacity_is_measured_as_such(nominal_and_weak) -> None:  # type: ignore[no-untyped-def]
    nom, weak = (r.value for r in nominal_and_weak)
    assert nom.identified and weak.identified
    for line in (*nom.fill, *nom.vent, *weak.fill, *weak.vent):
        assert line.source == "identified" and line.samples >= 20
    vent = weak.rates("vent", LEVELS) / nom.rates("vent", LEVELS)
    fill = weak.rates("fill", LEVELS) / nom.rates("fill", LEVELS)
    assert np.all(np.abs(vent - 0.7) <= 0.02), vent
    assert np.all(np.abs(fill - 0.7) <= 0.05), fill


def test_venting_depends_on_the_level_and_is_above_the_stated_prior(nominal_and_weak) -> None:  # type: ignore[no-untyped-def]
    nom = nominal_and_weak[0].value
    r = nom.rates("vent", LEVELS)
    # choked venting ∝ absolute pressure: (2.5 + 1.013) / (1 + 1.013) = 1.75 for an isothermal
    # chamber of fixed volume; the bellows grow as they fill, so the twin's factor is smaller,
    # but the dependence is far beyond the line's noise (σ ≈ 0.2 bar/s per sample)
    assert np.all(r[:, -1] / r[:, 0] > 1.2)
    # the stated 4 bar/s is below what the valves deliver at every level the stack commands
    assert np.all(r > 4.0)
    m = nominal_and_weak[0].metrics
    assert m["stated_bar_s"] == {"fill": 8.0, "vent": 4.0}
    assert m["min_rate_bar_s"]["vent"] == pytest.approx(float(r.min()), abs=0.1)


def test_the_experiment_stays_inside_the_pressure_limit() -> None:
    sim = load_config()
    cfg = sim.stack()
    sp, levels = step_design(cfg, _model())
    assert sp.max() <= cfg.safety.max_pressure_bar - cfg.learning.constraint_margin_bar + 1e-12
    assert sp.min() >= levels["pbar_low_bar"] - 1e-12
    assert levels["pbar_low_bar"] < cfg.arm.pbar_range_bar[0]  # venting seen below p̄'s range


def test_files_of_the_stage(nominal_and_weak, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from softarm.pipeline import save_result
    from softarm.pipeline.valves import load_valve_rates

    res = nominal_and_weak[0]
    save_result(res, tmp_path)
    back = load_valve_rates(tmp_path)
    assert back.vent == res.value.vent and back.fill == res.value.fill
    assert (tmp_path / "valve_steps.h5").is_file()
