"""The tracking floor under the valves' limits (softarm.ilc.constrained_floor).

The model is the twin's identified default at p̄ = 1.0 bar (η 7.98 N·m/bar, T 3.1 ms, d 0.135
N·m·s/rad, k 8.96 N·m/rad, M 0.2 kg, R0 0.3479 m) on both axes, upright; the move is the
cycle's return (α 30° → −30° in 0.3 s, min-jerk, β 0) with a short hold before and after.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.allocation import BellowsGeometry, xi_inverse
from softarm.control import trajectories as tr
from softarm.control.min_time import ValveLimits
from softarm.ilc.constrained_floor import Floor, shaped_reference, tracking_floor
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

ETA, T_LAG, D, K = 7.978, 3.146e-3, 0.1346, 8.956
STATED = ValveLimits(fill_rate_bar_s=8.0, vent_rate_bar_s=4.0, max_pressure_bar=3.0,
                     dp_limit_bar=1.5)  # fmt: skip
FAST = ValveLimits(fill_rate_bar_s=12.0, vent_rate_bar_s=6.0, max_pressure_bar=3.0,
                   dp_limit_bar=1.5)  # fmt: skip
DT = 0.02
TARGET = [math.radians(1.5), math.radians(1.0)]


def _model() -> LPVModel:
    ax = AxisModel(*(ParamPolynomial((v,)) for v in (ETA, T_LAG, D, K)))
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)


MODEL = _model()


def _return(duration_s: float = 0.3) -> tuple[dict[str, np.ndarray], tr.Trajectory]:
    t = tr.return_move(duration_s=duration_s, hold_before_s=0.1, hold_after_s=0.2,
                       pbar_bar=1.0, dt_s=DT)  # fmt: skip
    ref = {
        a: np.append(getattr(t, f"{a}_rad"), getattr(t, f"{a}_rad")[-1]) for a in ("alpha", "beta")
    }
    return ref, t


def _floor(lim: ValveLimits, allocation: str, duration_s: float = 0.3) -> Floor:
    ref, _ = _return(duration_s)
    return tracking_floor(MODEL, ref, 1.0, lim, weights_rad=TARGET, sample_dt_s=DT,
                          substeps=1, weighted_from=1, allocation=allocation)  # fmt: skip


def _check_limits(f: Floor, lim: ValveLimits, dt: float) -> None:
    p = f.pressures_bar
    rate = np.diff(p, axis=0) / dt
    assert rate.max() <= lim.fill_rate_bar_s * (1 + 1e-6) + 1e-6
    assert -rate.min() <= lim.vent_rate_bar_s * (1 + 1e-6) + 1e-6
    assert p.min() >= 1.0 - 1e-7 and p.max() <= lim.max_pressure_bar + 1e-7
    _, dpa, dpb = xi_inverse(p[:, 0], p[:, 1], p[:, 2], BellowsGeometry())
    assert max(np.abs(dpa).max(), np.abs(dpb).max()) <= lim.dp_limit_bar + 1e-7


def test_a_slow_move_is_tracked_exactly_by_both_allocations() -> None:
    # 1.2 s for 60°: the static Δp changes by 1.18 bar at well under the rates: the floor is 0
    for alloc in ("free", "delta"):
        f = _floor(STATED, alloc, duration_s=1.2)
        assert f.s < 1e-6, alloc
        assert max(f.max_error_rad.values()) < 1e-6


def test_the_stack_allocation_floor_lies_above_the_free_floor_and_falls_with_the_rates() -> None:
    # ξ keeps the lowest bellows at p̄: a subset of the free pressures, so its floor is never
    # lower; faster valves enlarge the set, so the floor cannot rise.
    free, delta = _floor(STATED, "free"), _floor(STATED, "delta")
    faster = _floor(FAST, "delta")
    assert free.s <= delta.s + 1e-7
    assert faster.s <= delta.s + 1e-7
    # the stated 4 bar/s venting cannot move 60° in 0.3 s through p̄: above the target
    assert delta.s > 1.0
    # and the ξ solution really keeps one bellows at p̄ at every sample
    assert np.allclose(delta.pressures_bar.min(axis=1), 1.0, atol=1e-7)
    for f in (free, delta, faster):
        _check_limits(f, STATED if f is not faster else FAST, DT)


def test_the_reported_error_is_the_models_error_of_the_reported_angles() -> None:
    ref, _ = _return()
    f = _floor(FAST, "delta")
    for i, a in enumerate(("alpha", "beta")):
        e = np.max(np.abs(ref[a][1:] - f.angle_rad[a][1:]))
        assert e == pytest.approx(f.max_error_rad[a], abs=1e-12)
        assert e <= TARGET[i] * f.s * (1 + 1e-6) + 1e-9


def test_shaped_reference_starts_and_ends_on_time_and_moves_monotonically() -> None:
    ref, t = _return()
    move = t.phase("return")
    out, f = shaped_reference(MODEL, ref, 1.0, FAST, rest_from=move.stop - 1,
                              rest_until=move.start - 1, sample_dt_s=DT, substeps=1)  # fmt: skip
    a = out["alpha"]
    assert np.allclose(a[: move.start], ref["alpha"][0], atol=1e-7)
    assert np.allclose(a[move.stop - 1 :], ref["alpha"][-1], atol=1e-7)
    assert np.all(np.diff(a) <= 1e-9)  # 30° → −30°
    assert np.array_equal(out["beta"], ref["beta"])
    # β stays within beta_weight of α's deviation on the model
    assert f.max_error_rad["beta"] <= 0.01 * f.s * (1 + 1e-6) + 1e-9


def test_shaped_reference_refuses_a_move_the_valves_cannot_make_on_time() -> None:
    # Holding +30° puts bellows B 0.68 bar above p̄ and −30° puts it at p̄: venting that within
    # the 0.3 s of the move needs at least 0.68 / 0.3 = 2.26 bar/s; at 2 bar/s nothing is feasible.
    ref, t = _return()
    move = t.phase("return")
    slow = ValveLimits(fill_rate_bar_s=8.0, vent_rate_bar_s=2.0, max_pressure_bar=3.0,
                       dp_limit_bar=1.5)  # fmt: skip
    with pytest.raises(ValueError, match="no schedule"):
        shaped_reference(MODEL, ref, 1.0, slow, rest_from=move.stop - 1,
                         rest_until=move.start - 1, sample_dt_s=DT, substeps=1)  # fmt: skip


@pytest.mark.parametrize(
    ("kw", "field"),
    [({"weights_rad": [0.0, 1.0]}, "weights_rad"), ({"allocation": "max"}, "allocation"),
     ({"substeps": 0}, "substeps")],
)  # fmt: skip
def test_bad_input_names_the_field(kw: dict[str, object], field: str) -> None:
    ref, _ = _return()
    args: dict[str, object] = {"weights_rad": TARGET, "sample_dt_s": DT, **kw}
    with pytest.raises(ValueError, match=field):
        tracking_floor(MODEL, ref, 1.0, STATED, **args)  # type: ignore[arg-type]


def test_identified_rate_lines_enter_the_floor_exactly() -> None:
    """Constant lines equal the two constants; a venting line that rises with the level gives
    an LP whose pressures respect r(p_k)·dt at every step (and a different floor)."""
    from softarm.model.valve_rates import RateLine, ValveRates

    ref, _ = _return()
    kw = {"weights_rad": TARGET, "sample_dt_s": DT, "substeps": 1, "weighted_from": 1,
          "allocation": "delta"}  # fmt: skip
    base = tracking_floor(MODEL, ref, 1.0, STATED, **kw)  # type: ignore[arg-type]
    same = tracking_floor(MODEL, ref, 1.0, STATED, valve=ValveRates.stated(8.0, 4.0), **kw)  # type: ignore[arg-type]
    assert same.s == pytest.approx(base.s, rel=1e-6, abs=1e-7)
    vent = RateLine(4.0, 2.0, 1.0, (1.0, 2.5), "identified", 50)  # 4 bar/s at p̄, faster above
    fill = RateLine(8.0)
    vr = ValveRates((fill, fill, fill), (vent, vent, vent))
    f = tracking_floor(MODEL, ref, 1.0, STATED, valve=vr, **kw)  # type: ignore[arg-type]
    p = f.pressures_bar
    fall = -np.diff(p, axis=0) / DT
    assert np.all(fall <= vent(p[:-1]) * (1 + 1e-6) + 1e-6)
    assert f.s < base.s - 1e-3  # faster venting above p̄ helps, and is used


def test_a_stiffness_path_bounds_the_bellows_and_a_hat_through_the_crossing_helps() -> None:
    """p̄(t) as the bellows' lower bound: a constant path is the constant p̄; raising p̄ by 0.2
    bar through the crossing (the lowest bellows need not vent to 1.0 bar) lowers the ξ floor
    at the stated rates, and the pressures respect the path."""
    from softarm.control.stiffness_path import return_alone

    ref, t = _return()
    kw = {"weights_rad": TARGET, "sample_dt_s": DT, "substeps": 1, "weighted_from": 1,
          "allocation": "delta"}  # fmt: skip
    base = tracking_floor(MODEL, ref, 1.0, STATED, **kw)  # type: ignore[arg-type]
    flat = tracking_floor(MODEL, ref, 1.0, STATED, pbar_path_bar=np.full(len(ref["alpha"]), 1.0),
                          **kw)  # type: ignore[arg-type]  # fmt: skip
    assert flat.s == pytest.approx(base.s, rel=1e-6, abs=1e-7)
    hat = np.asarray(return_alone(t, 0.2, (1.0, 1.2)).pbar_bar)
    path = np.append(hat, hat[-1])
    f = tracking_floor(MODEL, ref, 1.0, STATED, pbar_path_bar=path, **kw)  # type: ignore[arg-type]
    assert f.s < base.s - 0.1
    p = f.pressures_bar
    assert np.all(p.min(axis=1) >= path - 1e-7)  # every bellows at or above p̄(t)
    assert np.allclose(p.min(axis=1), path, atol=1e-6)  # ξ: the lowest one on it
    with pytest.raises(ValueError, match="pbar_path_bar"):
        tracking_floor(MODEL, ref, 1.0, STATED, pbar_path_bar=path[:-1], **kw)  # type: ignore[arg-type]
