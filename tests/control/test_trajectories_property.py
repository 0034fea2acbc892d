"""Property tests: valid waypoint lists give in-range trajectories, invalid ones TrajectoryError."""

from __future__ import annotations

import math

import numpy as np
from _control_standin import StandInModel
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.allocation import PAPER_GEOMETRY
from softarm.arm_spec import UPRIGHT
from softarm.control.trajectories import TrajectoryError, TrajectoryLimits
from softarm.control.waypoints import from_waypoints

MODEL = StandInModel()
# pressure not the subject here; angles, times are
LIMITS = TrajectoryLimits(p_max_bar=100.0, bellows=PAPER_GEOMETRY, gravity_dir=UPRIGHT)
DT = 0.02
AMAX = 65.0

angle = st.floats(-AMAX, AMAX)
pbar = st.floats(1.0, 1.2)
mass = st.floats(0.0, 0.3)
ticks = st.integers(1, 40)


@st.composite
def valid_waypoints(draw: st.DrawFn) -> list[dict]:
    wps = [{"alpha_deg": draw(angle), "beta_deg": draw(angle), "pbar_bar": draw(pbar)}]
    if draw(st.booleans()):
        wps[0]["hold_s"] = draw(st.integers(0, 10)) * DT
    n_end = round(wps[0].get("hold_s", 0.0) / DT)
    for _ in range(draw(st.integers(0, 5))):
        wp: dict = {"alpha_deg": draw(angle), "beta_deg": draw(angle), "pbar_bar": draw(pbar)}
        n = draw(ticks)
        if draw(st.booleans()):
            wp["duration_s"] = n * DT
        else:
            wp["t_s"] = (n_end + n) * DT
        n_end += n
        if draw(st.booleans()):
            wp["mass_kg"] = draw(mass)
        if draw(st.booleans()):
            h = draw(st.integers(0, 10))
            wp["hold_s"] = h * DT
            n_end += h
        wps.append(wp)
    return wps


@settings(max_examples=150, deadline=None)
@given(valid_waypoints())
def test_valid_waypoints_give_trajectories_within_range(wps: list[dict]) -> None:
    tr = from_waypoints(wps, model=MODEL, limits=LIMITS)
    assert np.all(np.abs(np.degrees(tr.alpha_rad)) <= AMAX + 1e-9)
    assert np.all(np.abs(np.degrees(tr.beta_rad)) <= AMAX + 1e-9)
    assert np.all((tr.pbar_bar >= 1.0 - 1e-12) & (tr.pbar_bar <= 1.2 + 1e-12))
    assert np.all(tr.mass_kg >= -1e-12)
    # every waypoint reached exactly at its sample
    n = round(wps[0].get("hold_s", 0.0) / DT)
    assert tr.alpha_rad[0] == math.radians(wps[0]["alpha_deg"])
    for wp in wps[1:]:
        n = round(wp["t_s"] / DT) if "t_s" in wp else n + round(wp["duration_s"] / DT)
        assert tr.alpha_rad[n] == math.radians(wp["alpha_deg"])
        assert tr.pbar_bar[n] == wp["pbar_bar"]
        n += round(wp.get("hold_s", 0.0) / DT)
    assert tr.n_samples == n + 1


not_a_number = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 10**400]),
    st.text(max_size=3),
    st.none(),
    st.booleans(),
    st.lists(st.integers(), max_size=2),
)
_outside = {  # numbers outside each field's allowed range
    "alpha_deg": st.floats(AMAX + 1e-6, 1e6) | st.floats(-1e6, -AMAX - 1e-6),
    "beta_deg": st.floats(AMAX + 1e-6, 1e6) | st.floats(-1e6, -AMAX - 1e-6),
    "pbar_bar": st.floats(1.2 + 1e-9, 1e3) | st.floats(-1e3, 1.0 - 1e-9),
    "mass_kg": st.floats(1.0 + 1e-9, 1e3) | st.floats(-1e3, -1e-9),
    "hold_s": st.floats(-1e3, -1e-9) | st.floats(600.0 + 1e-6, 1e9),
    "t_s": st.floats(-1e3, 0.0) | st.floats(1e4, 1e9),
    "duration_s": st.floats(-1e3, 0.0) | st.floats(600.0 + 1e-6, 1e9),
}
FIELDS = list(_outside)


@st.composite
def invalid_waypoints(draw: st.DrawFn) -> object:
    wps = draw(valid_waypoints())
    kind = draw(st.sampled_from(["value", "drop", "unknown", "not_mapping", "time", "container"]))
    i = draw(st.integers(0, len(wps) - 1))
    if kind == "value":
        field = draw(st.sampled_from(FIELDS))
        if i == 0 and field in ("t_s", "duration_s"):
            wps[i][field] = draw(st.floats(0.01, 5.0))  # the start must be at t = 0
        else:
            wps[i].pop("t_s" if field == "duration_s" else "duration_s", None)
            wps[i][field] = draw(_outside[field] | not_a_number)
    elif kind == "drop":
        del wps[i][draw(st.sampled_from(["alpha_deg", "beta_deg", "pbar_bar"]))]
    elif kind == "unknown":
        wps[i][draw(st.sampled_from(["speed", "alpha", "t", "1"]))] = 1.0
    elif kind == "not_mapping":
        wps[i] = draw(st.one_of(st.none(), st.integers(), st.text(), st.lists(st.floats())))
    elif kind == "time":
        if len(wps) < 2:
            return []
        wps[-1].pop("duration_s", None)
        wps[-1]["t_s"] = draw(st.floats(-1.0, 0.0))  # not after the previous waypoint
    else:
        return draw(st.one_of(st.none(), st.text(), st.integers(), st.just({"waypoints": 1})))
    return wps


@settings(max_examples=300, deadline=None)
@given(invalid_waypoints())
def test_invalid_waypoints_raise_trajectory_error_only(wps: object) -> None:
    try:
        from_waypoints(wps, model=MODEL, limits=LIMITS)  # type: ignore[arg-type]
    except TrajectoryError:
        return
    raise AssertionError(f"accepted invalid waypoints {wps!r}")
