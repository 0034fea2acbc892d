"""The cycle's minimum-time bound (softarm.tasks.min_cycle): which parts, their sum, bad input."""

from __future__ import annotations

import pytest

from softarm.config import ConfigError, load_stack_config
from softarm.control.min_time import ValveLimits, move_bound
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.tasks.min_cycle import cycle_bound, valve_limits


def _model() -> LPVModel:
    ax = AxisModel(*(ParamPolynomial((v,)) for v in (7.978, 3.146e-3, 0.1346, 8.956)))
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)


MODEL = _model()


@pytest.fixture(scope="module")
def default_bound():  # type: ignore[no-untyped-def]
    return cycle_bound(load_stack_config(None, []), MODEL, dt_s=2e-3)


def test_parts_of_the_default_cycle(default_bound) -> None:  # type: ignore[no-untyped-def]
    b = default_bound
    # p̄ 1.0 → 1.2 bar at the fill rate 8 bar/s and back at the vent rate 4 bar/s
    assert b.approach_s == pytest.approx(0.2 / 8.0)
    assert b.retract_s == pytest.approx(0.2 / 4.0)
    # fixed by the task: the adhere dwell and the ejection pulse as planned
    assert b.seal_s == pytest.approx(0.12) and b.eject_s == pytest.approx(0.06)
    lim = ValveLimits(8.0, 4.0, 3.0, 1.5)
    carry = move_bound(MODEL, lim, axis="alpha", start_deg=-30, end_deg=30, pbar_bar=1.0,
                       mass_kg=0.2, dt_s=2e-3)  # fmt: skip
    back = move_bound(MODEL, lim, axis="alpha", start_deg=30, end_deg=-30, pbar_bar=1.0,
                      mass_kg=0.0, dt_s=2e-3)  # fmt: skip
    assert b.carry_s == carry.time_s and b.return_s == back.time_s
    assert b.return_s < b.carry_s  # without the object the link is lighter
    assert b.cycle_s == pytest.approx(b.valve_bounded_s + b.fixed_s)
    assert b.cycle_s == pytest.approx(0.025 + 0.12 + 0.05 + b.carry_s + 0.06 + b.return_s)
    assert set(b.to_dict()) >= {"cycle_s", "valve_bounded_s", "fixed_by_task_s"}


def test_time_scale_changes_only_the_task_parts(default_bound) -> None:  # type: ignore[no-untyped-def]
    uniform = ["pick_and_place.time_scale=0.5", "pick_and_place.pick_min_scale=0.5"]
    b = cycle_bound(load_stack_config(None, uniform), MODEL, dt_s=2e-3)
    assert b.seal_s == pytest.approx(0.06)  # 0.12 s × 0.5
    # by default the pick keeps what the period allows: the dwell × pick_scale (0.75 here)
    kept = cycle_bound(load_stack_config(None, uniform[:1]), MODEL, dt_s=2e-3)
    assert kept.seal_s == pytest.approx(0.08)  # round(0.12 × 0.75 / 0.02) samples
    assert b.eject_s == pytest.approx(0.06)  # the pulse is never scaled
    assert b.valve_bounded_s == pytest.approx(default_bound.valve_bounded_s)


def test_no_venting_limit_is_refused_naming_the_key() -> None:
    cfg = load_stack_config(None, ["learning.valve_rate_bar_s=0"])
    with pytest.raises(ValueError, match=r"learning\.valve_rate_bar_s"):
        valve_limits(cfg)
    with pytest.raises(ValueError, match=r"learning\.valve_rate_bar_s"):
        cycle_bound(cfg, MODEL)


def test_a_gravity_loaded_move_is_refused() -> None:
    cfg = load_stack_config(None, ["arm.orientation=lying"])
    with pytest.raises(ValueError, match="gravity loads alpha"):
        cycle_bound(cfg, MODEL, dt_s=2e-3)


def test_out_of_range_config_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="valve_fill_rate_bar_s"):
        load_stack_config(None, ["learning.valve_fill_rate_bar_s=-1"])
