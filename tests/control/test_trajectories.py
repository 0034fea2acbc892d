"""Trajectories: smoothness, exact endpoints and timing, built-ins, waypoint validation, files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.allocation import PAPER_GEOMETRY, BellowsGeometry, max_pressure
from softarm.arm_spec import UPRIGHT, gravity_direction
from softarm.control.feedforward import static_hold_dp
from softarm.control.trajectories import (
    Trajectory,
    TrajectoryError,
    TrajectoryLimits,
    carry,
    check_trajectory,
    concatenate,
    hold,
    lift_bump,
    min_jerk,
    pbar_ramp,
    pick,
    return_move,
)
from softarm.control.waypoints import from_waypoints, load_trajectory

DT = 0.02  # the default outer period (timing.outer_rate_hz = 50)

MODEL = StandInModel()
PAPER_ARM = {"bellows": PAPER_GEOMETRY, "gravity_dir": UPRIGHT}  # the paper's placement, upright
LIMITS = TrajectoryLimits(**PAPER_ARM)


def _derivative_estimates(x: np.ndarray, dt: float) -> tuple[float, float, float]:
    """max |Δx|/dt, |Δ²x|/dt², |Δ³x|/dt³ of a sampled signal."""
    return tuple(float(np.max(np.abs(np.diff(x, k)))) / dt**k for k in (1, 2, 3))  # type: ignore[return-value]


def test_min_jerk_and_bump_end_conditions_are_exact() -> None:
    s = min_jerk(30)
    assert s[0] == 0.0 and s[-1] == 1.0
    assert np.all(np.diff(s) > 0)  # monotone: no overshoot of the target
    b = lift_bump(30, 0.35)
    assert b[0] == 0.0 and b[-1] == 0.0
    assert np.argmax(lift_bump(100, 0.35)) == 35 and np.max(lift_bump(100, 0.35)) == pytest.approx(
        1
    )


@pytest.mark.parametrize(
    ("builder", "pbar"),
    [
        (carry, {"pbar_bar": 1.0}),
        (return_move, {"pbar_bar": 1.0}),
        (pick, {"pbar_low_bar": 1.0, "pbar_high_bar": 1.2}),
    ],
)
def test_trajectories_are_c2_smooth(builder, pbar: dict) -> None:
    # Sample the same trajectory at dt and dt/2. If velocity and acceleration are continuous,
    # the difference quotients up to third order converge (jerk is bounded) and the estimates
    # agree within the O(dt) discretisation change (10 %). An acceleration jump Δa would make the
    # third quotient ≈ Δa/dt, i.e. double when dt halves. Rounding noise of the quotients is
    # ≈ 8 ε |x| / dt³ ≈ 1.4e-5 at dt = 0.5 ms: absolute slack 1e-4.
    dts = (1e-3, 5e-4)
    est = []
    for dt in dts:
        tr = builder(dt_s=dt, **pbar)
        est.append([_derivative_estimates(getattr(tr, f), dt) for f in ("alpha_rad", "beta_rad")])
    for axis in range(2):
        for k in range(3):
            coarse, fine = est[0][axis][k], est[1][axis][k]
            assert fine <= 1.1 * coarse + 1e-4


def test_carry_endpoints_timing_and_lift() -> None:
    tr = carry(pbar_bar=1.0, dt_s=DT)
    move = tr.phase("carry")
    i0, i1 = move.start - 1, move.stop - 1
    assert i0 * tr.dt_s == pytest.approx(0.1) and (i1 - i0) * tr.dt_s == pytest.approx(0.6)
    assert tr.alpha_rad[i0] == math.radians(-30.0) and tr.alpha_rad[i1] == math.radians(30.0)
    assert tr.beta_rad[i0] == 0.0 and tr.beta_rad[i1] == 0.0
    beta_peak = int(np.argmax(tr.beta_rad))
    assert math.degrees(tr.beta_rad[beta_peak]) == pytest.approx(10.0, abs=0.1)
    assert (beta_peak - i0) / (i1 - i0) == pytest.approx(0.35, abs=1.0 / 30)  # lifts early
    assert np.all(tr.mass_kg == 0.2) and np.all(tr.pbar_bar == 1.0)
    assert tr.duration_s == pytest.approx(0.9)
    np.testing.assert_array_equal(tr.time_s, np.arange(tr.n_samples) * 0.02)


def test_return_and_pick() -> None:
    r = return_move(pbar_bar=1.0, dt_s=DT)
    sl = r.phase("return")
    assert (sl.stop - sl.start) * r.dt_s == pytest.approx(0.3)
    assert r.alpha_rad[-1] == math.radians(-30.0) and np.all(r.mass_kg == 0.0)
    p = pick(pbar_low_bar=1.0, pbar_high_bar=1.2, ramp_s=0.5, dt_s=DT)
    up = p.phase("approach")
    assert (up.stop - up.start) * p.dt_s == pytest.approx(0.5)
    assert p.pbar_bar[up.start - 1] == 1.0 and p.pbar_bar[up.stop - 1] == 1.2
    assert np.all(p.alpha_rad == math.radians(-30.0))  # angles held
    assert p.mass_kg[p.phase("adhere").stop - 1] == 0.2 and p.pbar_bar[-1] == 1.0
    ramp = pbar_ramp(1.0, 1.2, 0.4, hold_after_s=0.1, dt_s=DT)
    assert ramp.pbar_bar[-1] == 1.2 and ramp.duration_s == pytest.approx(0.5)


def test_pick_and_place_cycle_concatenates_with_shifted_phases() -> None:
    parts = [
        pick(pbar_low_bar=1.0, pbar_high_bar=1.2, dt_s=DT),
        carry(pbar_bar=1.0, dt_s=DT),
        hold(0.2, 30.0, 0.0, 1.0, 0.2, 0.0, name="release", dt_s=DT),
        return_move(pbar_bar=1.0, dt_s=DT),
    ]
    cycle = concatenate(parts)
    assert cycle.n_samples == sum(p.n_samples for p in parts) - 3
    assert cycle.duration_s == pytest.approx(sum(p.duration_s for p in parts))
    sl = cycle.phase("carry")
    np.testing.assert_array_equal(cycle.alpha_rad[sl], parts[1].alpha_rad[parts[1].phase("carry")])
    assert cycle.mass_kg[cycle.phase("release").stop - 1] == 0.0
    with pytest.raises(TrajectoryError, match="alpha_rad jumps"):
        concatenate([carry(pbar_bar=1.0, dt_s=DT), carry(pbar_bar=1.0, dt_s=DT)])
    with pytest.raises(TrajectoryError, match="mass_kg jumps"):
        concatenate(
            [carry(pbar_bar=1.0, dt_s=DT), return_move(pbar_bar=1.0, dt_s=DT)]
        )  # the load must be released first


@pytest.mark.parametrize("angles", [(0.0, 120.0, 240.0), (0.0, 100.0, 230.0)])
@pytest.mark.parametrize("orientation", ["upright", "hanging", "lying"])
def test_pressure_check_uses_the_arms_placement_and_gravity(angles, orientation: str) -> None:
    # β to 40° with 0.5 kg at 1.2 bar: the peak bellows pressure of the static hold is ξ of the
    # arm's placement applied to k θ/η + the feedforward along the arm's gravity direction; the
    # check accepts a limit 5 mbar above that peak and refuses one 5 mbar below it.
    geometry, g_dir = BellowsGeometry(angles), gravity_direction(orientation)
    wps = [{"alpha_deg": 0, "beta_deg": 0, "pbar_bar": 1.2}, {"duration_s": 0.4, "alpha_deg": 0,
           "beta_deg": 40, "pbar_bar": 1.2, "mass_kg": 0.5}]  # fmt: skip
    dp = static_hold_dp(MODEL, 0.0, math.radians(40.0), 1.2, 0.5, gravity_dir=g_dir)
    peak = float(max_pressure(1.2, *dp, geometry))
    arm = {"bellows": geometry, "gravity_dir": g_dir}
    from_waypoints(wps, model=MODEL, limits=TrajectoryLimits(p_max_bar=peak + 0.005, **arm))
    with pytest.raises(TrajectoryError, match=r"waypoint 1 \(sample \d+\): pressure"):
        from_waypoints(wps, model=MODEL, limits=TrajectoryLimits(p_max_bar=peak - 0.005, **arm))


def test_peaks_differ_between_arms() -> None:
    # the case above is not vacuous: placement and orientation move the peak by > 0.2 bar
    dp_up = static_hold_dp(MODEL, 0.0, math.radians(40.0), 1.2, 0.5, gravity_dir=UPRIGHT)
    dp_hang = static_hold_dp(
        MODEL, 0.0, math.radians(40.0), 1.2, 0.5, gravity_dir=gravity_direction("hanging")
    )
    paper, other = PAPER_GEOMETRY, BellowsGeometry((0.0, 100.0, 230.0))
    assert float(max_pressure(1.2, *dp_up, other) - max_pressure(1.2, *dp_up, paper)) > 0.2
    assert float(max_pressure(1.2, *dp_up, paper) - max_pressure(1.2, *dp_hang, paper)) > 0.2


def test_pressure_check_without_the_arm_is_refused() -> None:
    traj = hold(0.2, 10.0, 0.0, 1.1, dt_s=DT)
    check_trajectory(traj, MODEL, TrajectoryLimits(**PAPER_ARM))
    for missing in ("bellows", "gravity_dir"):
        arm = {k: v for k, v in PAPER_ARM.items() if k != missing}
        with pytest.raises(ValueError, match=f"TrajectoryLimits.{missing}"):
            check_trajectory(traj, MODEL, TrajectoryLimits(**arm))  # type: ignore[arg-type]


WP = [
    {"alpha_deg": 0.0, "beta_deg": 0.0, "pbar_bar": 1.0, "hold_s": 0.2},
    {"duration_s": 0.6, "alpha_deg": 40.0, "beta_deg": 10.0, "pbar_bar": 1.1, "mass_kg": 0.2},
    {"t_s": 1.2, "alpha_deg": -20.0, "beta_deg": 0.0, "pbar_bar": 1.2, "hold_s": 0.1},
]


def test_waypoints_are_hit_exactly_at_their_time() -> None:
    tr = from_waypoints(WP, model=MODEL, limits=LIMITS)
    for i, t, a in ((1, 0.8, 40.0), (2, 1.2, -20.0)):
        n = round(t / tr.dt_s)
        assert tr.alpha_rad[n] == math.radians(a)
        assert tr.phase(f"move_{i}").stop - 1 == n
    assert tr.duration_s == pytest.approx(1.3)
    assert tr.mass_kg[-1] == 0.2  # mass carried over from waypoint 1
    assert tr.pbar_bar[round(0.8 / 0.02)] == 1.1


@pytest.mark.parametrize(
    ("index", "change", "match"),
    [
        (1, {"alpha_deg": 70.0}, r"waypoint 1: alpha_deg = 70.0 outside \[-65, 65\]"),
        (0, {"beta_deg": -66.0}, r"waypoint 0: beta_deg .* outside \[-65, 65\]"),
        (2, {"pbar_bar": 1.3}, r"waypoint 2: pbar_bar .* outside \[1, 1.2\] bar"),
        (1, {"mass_kg": -0.1}, r"waypoint 1: mass_kg .* outside \[0, 1\] kg"),
        (
            2,
            {"t_s": 0.8},
            r"waypoint 2: t_s = 0.8 outside \[0.82, 600\] s \(the previous waypoint ends at",
        ),
        (1, {"duration_s": 0.61}, r"waypoint 1: .*multiple of dt"),
        (1, {"t_s": 1.0}, r"waypoint 1: exactly one of t_s or duration_s"),
        (0, {"t_s": 0.5}, r"waypoint 0: t_s .*start at t = 0"),
        (1, {"alpha": 3.0}, r"waypoint 1: unknown field"),
        (1, {"alpha_deg": "40"}, r"waypoint 1: alpha_deg must be a finite number"),
        (1, {"alpha_deg": math.nan}, r"waypoint 1: alpha_deg must be a finite number"),
        (2, {"hold_s": -1.0}, r"waypoint 2: hold_s"),
    ],
)
def test_invalid_waypoints_name_index_field_and_range(index: int, change: dict, match: str) -> None:
    wps = [dict(w) for w in WP]
    wps[index].update(change)
    with pytest.raises(TrajectoryError, match=match):
        from_waypoints(wps, model=MODEL, limits=LIMITS)


def test_missing_field_and_pressure_limit() -> None:
    wps = [dict(w) for w in WP]
    del wps[1]["pbar_bar"]
    with pytest.raises(TrajectoryError, match="waypoint 1: missing required field pbar_bar"):
        from_waypoints(wps)
    # 60° at p̄ = 1.2 bar needs k θ/η ≈ 1.26 bar in Δp_α → bellows p̄ + 2/√3 · 1.26 ≈ 2.65 bar
    far = [{"alpha_deg": 0, "beta_deg": 0, "pbar_bar": 1.2}, {"duration_s": 0.4, "alpha_deg": 60,
           "beta_deg": 0, "pbar_bar": 1.2}]  # fmt: skip
    from_waypoints(far, model=MODEL, limits=TrajectoryLimits(p_max_bar=2.7, **PAPER_ARM))
    with pytest.raises(
        TrajectoryError, match=r"waypoint 1 \(sample \d+\): pressure.*allowed \[1.2, 2.5\] bar"
    ):
        from_waypoints(far, model=MODEL, limits=TrajectoryLimits(p_max_bar=2.5, **PAPER_ARM))


@pytest.mark.parametrize("suffix", [".yaml", ".json", ".toml"])
def test_load_from_file(tmp_path, suffix: str) -> None:
    path = tmp_path / f"traj{suffix}"
    if suffix == ".toml":
        lines = []
        for w in WP:
            lines.append("[[waypoints]]")
            lines += [f"{k} = {v}" for k, v in w.items()]
        path.write_text("\n".join(lines))
    elif suffix == ".json":
        path.write_text(json.dumps({"waypoints": WP}))
    else:
        import yaml

        path.write_text(yaml.safe_dump(WP))
    tr = load_trajectory(path, model=MODEL, limits=LIMITS)
    ref = from_waypoints(WP, model=MODEL, limits=LIMITS)
    np.testing.assert_array_equal(tr.alpha_rad, ref.alpha_rad)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(TrajectoryError, match=r"bad\.json: cannot parse"):
        load_trajectory(bad)
    with pytest.raises(TrajectoryError, match="unknown top-level keys"):
        from_waypoints({"waypoints": WP, "speed": 2})


def test_trajectory_arrays_are_read_only_and_validated() -> None:
    tr = carry(pbar_bar=1.0, dt_s=DT)
    with pytest.raises(ValueError):
        tr.alpha_rad[0] = 1.0
    with pytest.raises(TrajectoryError, match="beta_rad has 2 samples"):
        Trajectory(0.02, np.zeros(3), np.zeros(2), np.ones(3), np.zeros(3))
