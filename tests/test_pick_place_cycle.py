"""Cycle construction, gripper commands, mass schedule, warm-start seams and resampling."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from softarm.backends.base import Vacuum
from softarm.config import PickAndPlace
from softarm.control import trajectories as tr
from softarm.simconfig import load_config
from softarm.tasks import cycle as cy

DT = 0.02


def _cycle(**kw: float) -> cy.Cycle:
    return cy.build_cycle(PickAndPlace(**kw), 0.2, (1.0, 1.2), dt_s=DT)


def test_default_cycle_timing_matches_the_paper() -> None:
    c = _cycle()
    t = c.trajectory
    assert t.n_samples == 140  # samples 0 … 139: the period is 139 · 20 ms = 2.78 s
    assert c.timing.cycle_s == pytest.approx(2.78, abs=1e-12)
    assert t.duration_s == pytest.approx(2.78, abs=1e-12)
    # a transition phase starts at the pose of sample start − 1
    assert (t.phase("carry").start - 1) * DT == pytest.approx(1.02)  # paper Fig. 11: 1.02 s
    assert (t.phase("carry").stop - t.phase("carry").start) * DT == pytest.approx(0.6)
    assert (t.phase("return").stop - t.phase("return").start) * DT == pytest.approx(0.3)
    groups = [t.phase(g) for g in ("I", "II", "E", "III")]
    assert groups[0].start == 1 and groups[-1].stop == t.n_samples
    for a, b in itertools.pairwise(groups):
        assert a.stop == b.start  # the groups tile the cycle


def test_cycle_poses_pbar_and_closure() -> None:
    c = _cycle()
    t = c.trajectory
    a = np.degrees(t.alpha_rad)
    assert a[0] == pytest.approx(-30.0) and a[-1] == pytest.approx(-30.0)
    assert a[t.phase("carry").stop - 1] == pytest.approx(30.0)
    assert float(np.max(t.pbar_bar)) == pytest.approx(1.2)
    assert np.all(t.pbar_bar[t.phase("carry")] == 1.0)  # p̄ constant in II and III (paper)
    assert np.all(t.pbar_bar[t.phase("III")] == 1.0)
    cy.check_cycle(c, None, tr.TrajectoryLimits())


def test_lift_clears_the_tray_rim_before_leaving_the_pocket() -> None:
    """β must be 5° above the pick elevation while |α − α_pick| ∈ (4°, 12°) (twin scene)."""
    t = _cycle().trajectory
    w = t.phase("carry")
    da = np.degrees(t.alpha_rad[w]) + 30.0
    b = np.degrees(t.beta_rad[w])
    over_tray = (np.abs(da) > 4.0) & (np.abs(da) < 12.0)
    assert over_tray.any()
    assert float(np.min(b[over_tray])) > 5.0


def test_vacuum_commands_follow_the_phases() -> None:
    c = _cycle()
    t = c.trajectory
    v = np.array([int(x) for x in c.vacuum])
    assert len(c.vacuum) == t.n_samples
    assert np.all(v[: t.phase("approach").start] == Vacuum.OFF)
    assert np.all(v[t.phase("approach").start : t.phase("E").start] == Vacuum.ON)
    assert np.all(v[t.phase("E")] == Vacuum.EJECT)
    assert np.sum(v == Vacuum.EJECT) == 3  # capped pulse 60 ms
    assert np.all(v[t.phase("E").stop :] == Vacuum.OFF)


def test_mass_schedule_is_continuous_and_bounded() -> None:
    """0 → m after the seal (adhere), m → 0 over (E); min-jerk steps bounded by the rate."""
    c = _cycle()
    m = c.trajectory.mass_kg
    t = c.trajectory
    assert m[0] == 0.0 and m[-1] == 0.0
    assert np.all(m[t.phase("carry")] == pytest.approx(0.2))
    assert np.all(m[: t.phase("adhere").start] == 0.0)
    # min-jerk over n steps: largest step = m (s(k/n) − s((k−1)/n)) ≤ 1.875 m / n
    for name in ("adhere", "eject"):
        w = t.phase(name)
        n = w.stop - w.start
        steps = np.abs(np.diff(m[w.start - 1 : w.stop]))
        assert float(np.max(steps)) <= 1.875 * 0.2 / n + 1e-12
    assert np.all((m >= 0) & (m <= 0.2 + 1e-12))


def test_time_scale_and_bad_timing() -> None:
    c = _cycle(time_scale=0.8)
    assert c.timing.cycle_s == pytest.approx(round(2.78 * 0.8 / DT) * DT)
    assert c.timing.eject_s == pytest.approx(0.06)  # the pulse is not scaled
    with pytest.raises(tr.TrajectoryError, match="cycle_s"):
        _cycle(cycle_s=2.0)
    cfg = load_config(None, ["pick_and_place.carry_s=0.5"])
    assert cy.cycle_timing(cfg.pick_and_place, dt_s=DT).return_hold_s == pytest.approx(
        0.62
    )  # 0.52 s + 0.1 s


_MOVES = ("pick_hold_s", "carry_s", "place_dwell_s", "eject_s", "release_hold_s", "return_s")


def test_a_shorter_cycle_keeps_the_pick_from_the_final_hold() -> None:
    """time_scale 0.8 (2.22 s): the pick's ramps and seal dwell keep their configured durations
    (pick_min_scale 1), every other phase is scaled as before, the period is unchanged and the
    final hold gives up exactly what the pick keeps."""
    kept = cy.cycle_timing(PickAndPlace(time_scale=0.8), DT)
    uniform = cy.cycle_timing(PickAndPlace(time_scale=0.8, pick_min_scale=0.8), DT)
    assert kept.pick_ramp_s == pytest.approx(0.4) and kept.pick_dwell_s == pytest.approx(0.12)
    assert uniform.pick_ramp_s == pytest.approx(0.32) and uniform.pick_dwell_s == pytest.approx(0.1)
    for name in _MOVES:
        assert getattr(kept, name) == pytest.approx(getattr(uniform, name))
    assert kept.cycle_s == pytest.approx(uniform.cycle_s)
    extra = 2 * (kept.pick_ramp_s - uniform.pick_ramp_s) + kept.pick_dwell_s - uniform.pick_dwell_s
    assert uniform.return_hold_s - kept.return_hold_s == pytest.approx(extra)
    assert cy.pick_scale(PickAndPlace(time_scale=0.8), DT) == pytest.approx(1.0)


def test_the_pick_scale_is_the_largest_that_fits() -> None:
    """1.6 s: the whole pick does not fit; the scale is the largest on its 0.001 grid whose
    phases fit the period, so 0.001 more would not fit and the final hold is what is left."""
    pp = PickAndPlace(time_scale=1.6 / 2.78)
    sp = cy.pick_scale(pp, DT)
    assert pp.time_scale < sp < 1.0
    tm = cy.cycle_timing(pp, DT)
    assert tm.return_hold_s >= 0.0
    assert tm.cycle_s == pytest.approx(round(1.6 / DT) * DT)
    period = round(pp.cycle_s * pp.time_scale / DT)
    assert cy._used(cy._counts(pp, DT, sp)) <= period
    assert cy._used(cy._counts(pp, DT, sp + 0.001)) > period  # the next scale does not fit
    assert (
        tm.pick_ramp_s
        > cy.cycle_timing(
            PickAndPlace(time_scale=pp.time_scale, pick_min_scale=0.21), DT
        ).pick_ramp_s
    )


def test_pick_scale_is_time_scale_when_not_shortened() -> None:
    """pick_min_scale at or below time_scale, and any slower cycle (time_scale ≥ 1): the pick is
    scaled as every other phase (the default 2.78 s cycle is unchanged)."""
    for s, smin in ((0.7, 0.5), (0.7, 0.7), (1.0, 1.0), (1.3, 1.0)):
        assert cy.pick_scale(PickAndPlace(time_scale=s, pick_min_scale=smin), DT) == s
    assert cy.cycle_timing(PickAndPlace(), DT).return_hold_s == pytest.approx(0.52)
    ramp = cy.cycle_timing(PickAndPlace(time_scale=1.3), DT).pick_ramp_s
    assert ramp == pytest.approx(0.52)


def test_pick_min_scale_out_of_range_names_the_key() -> None:
    from softarm.config import ConfigError

    for bad in ("0.1", "1.5"):
        with pytest.raises(ConfigError, match="pick_min_scale"):
            load_config(None, [f"pick_and_place.pick_min_scale={bad}"])


def test_raised_cosine_blend_is_smooth() -> None:
    n, seam, width = 40, 20, 6
    left, right = np.zeros(n), np.ones(n)
    out = cy.blend([left, right], [seam], width)
    k0 = seam - width // 2
    assert np.all(out[:k0] == 0.0) and np.all(out[k0 + width :] == 1.0)
    steps = np.diff(out)
    assert np.all(steps >= 0)
    # w_i = (1 − cos(π(i + ½)/B))/2: steps ≤ sin(π/(2B)), against a jump of 1 without blending
    assert float(np.max(steps)) <= math.sin(math.pi / (2 * width)) + 1e-12
    w = cy.raised_cosine(width)
    assert np.allclose(w + w[::-1], 1.0)  # symmetric cross-fade
    same = cy.blend([np.full(n, 0.3), np.full(n, 0.3)], [seam], width)
    assert np.allclose(same, 0.3)
    hard = cy.blend([left, right], [seam], 0)
    assert hard[seam - 1] == 0.0 and hard[seam] == 1.0


def _source(task: tr.Trajectory, anchor: str, value: float) -> cy.PhaseSource:
    u = np.full(task.n_samples, value)
    u[task.phase(anchor).start] = 10 * value  # a marker on the anchor sample
    return cy.PhaseSource(task, {"alpha": u, "beta": -u}, anchor, 5)


def test_warm_start_aligns_each_phase_on_its_anchor() -> None:
    c = _cycle().with_preroll(1.0)
    t = c.trajectory
    srcs = {
        "pick": _source(
            tr.pick(
                pbar_low_bar=1.0, pbar_high_bar=1.2, ramp_s=0.4, dwell_s=0.12, load_kg=0.0, dt_s=DT
            ),
            "approach",
            1.0,
        ),
        "carry": _source(tr.carry(pbar_bar=1.0, dt_s=DT), "carry", 2.0),
        "return": _source(tr.return_move(pbar_bar=1.0, dt_s=DT), "return", 3.0),
    }
    u = cy.warm_start(c, srcs, 0, ("alpha", "beta"))
    assert u["alpha"].shape == (t.n_samples,)
    assert u["alpha"][t.phase("approach").start] == 10.0
    assert u["alpha"][t.phase("carry").start] == 20.0
    assert u["alpha"][t.phase("return").start] == 30.0
    assert np.allclose(u["beta"], -u["alpha"])
    assert u["alpha"][t.phase("carry").start - 6] == 1.0  # before the seam: the pick's
    assert u["alpha"][t.phase("carry").start - 5] == 2.0  # from the seam: the carry's


def test_resample_maps_phase_boundaries() -> None:
    old = _cycle().with_preroll(1.0).trajectory
    new = _cycle(time_scale=0.7).with_preroll(1.0).trajectory
    u = np.arange(old.n_samples, dtype=float)
    v = cy.resample(u, old, new)
    assert v.shape == (new.n_samples,)
    for name in ("preroll", "carry", "eject", "return"):
        assert v[new.phase(name).stop - 1] == pytest.approx(old.phase(name).stop - 1)
    assert np.all(np.diff(v) >= 0)
    assert np.allclose(cy.resample(u, old, old), u)


def test_the_approach_can_stop_below_the_top_of_a_wider_range() -> None:
    wide = (1.0, 1.6)
    pp = PickAndPlace(approach_pbar_bar=1.2)
    c = cy.build_cycle(pp, 0.2, wide, dt_s=DT)
    p = np.asarray(c.trajectory.pbar_bar)
    assert p.max() == pytest.approx(1.2) and p.min() == pytest.approx(1.0)
    # the default is the range's top, as before
    top = np.asarray(cy.build_cycle(PickAndPlace(), 0.2, wide, dt_s=DT).trajectory.pbar_bar)
    assert top.max() == pytest.approx(1.6)
    with pytest.raises(tr.TrajectoryError, match="approach_pbar_bar"):
        cy.approach_range(PickAndPlace(approach_pbar_bar=1.7), wide)
    with pytest.raises(tr.TrajectoryError, match="approach_pbar_bar"):
        cy.approach_range(PickAndPlace(approach_pbar_bar=1.0), wide)


def test_trial_summary_measures_the_return_over_return_and_its_hold() -> None:
    from softarm.runner import RunLog
    from softarm.tasks.cycle_record import trial_summary

    c = _cycle().with_preroll(0.2)
    t = c.trajectory
    n = t.n_samples
    y = {a: np.asarray(getattr(t, f"{a}_rad"), float).copy() for a in ("alpha", "beta")}
    k = t.phase("return_hold").start + 3
    y["alpha"][k] -= math.radians(2.0)  # 2° behind in the return hold only
    log = RunLog(
        time_s=np.arange(n + 1) * DT,
        measured={
            "valid": np.ones(n + 1),
            **{f"{a}_rad": np.append(v, v[-1]) for a, v in y.items()},
        },
    )
    s = trial_summary(log, c)
    assert s["return_max_error_deg"]["alpha"] == pytest.approx(2.0)
    assert s["return_max_error_deg"]["beta"] == pytest.approx(0.0, abs=1e-12)
    assert s["eject_max_error_deg"]["alpha"] == pytest.approx(0.0, abs=1e-12)


def test_the_return_stiffness_example_plans_the_held_return_and_the_papers_pick() -> None:
    from pathlib import Path

    from softarm.control import stiffness_path as sp

    path = Path(__file__).resolve().parents[1] / "examples" / "return_stiffness.yaml"
    cfg = load_config(path).stack()
    pp = cfg.pick_and_place
    c = cy.build_cycle(pp, 0.2, cfg.arm.pbar_range_bar, dt_s=DT)
    shape = pp.return_stiffness_shape
    t = sp.apply_path(c.trajectory, sp.StiffnessPath.from_vector(pp.stiffness_path_bar),
                      cfg.arm.pbar_range_bar, shape)  # fmt: skip
    p = np.asarray(t.pbar_bar)
    ret, hold = t.phase("return"), t.phase("return_hold")
    assert p[: t.phase("carry").start].max() == pytest.approx(1.2)  # the approach's top
    assert p[ret.stop - 1] == pytest.approx(1.5) and p[hold.stop - 1] == pytest.approx(1.0)
    assert cfg.control.trial_gain_max_rel > 0


def test_the_pressure_record_counts_the_rows_the_clip_cut() -> None:
    """The highest commanded setpoint and the clip's cuts of one run (every row sent), and
    their summary over trials (one record from an older run without them)."""
    from softarm.runner import RunLog
    from softarm.tasks.pick_and_place import pressure_summary
    from softarm.tasks.tracking import command_pressures

    n = 40
    sp = np.full((n + 1, 3), 1.0)
    sp[5] = (3.0, 1.0, 0.0)
    sp[n] = (2.5, 1.0, 1.0)  # the run's last row is sent too
    cut = np.zeros(n + 1)
    cut[[5, n]] = 1.0
    meas = np.full((n + 1, 3), 1.0)
    meas[6] = (3.02, 1.0, np.nan)  # the bellows overshoots the clipped setpoint; a NaN reading
    log = RunLog(
        time_s=np.arange(n + 1) * DT,
        command={"p_sp_bar": sp},
        measured={"p_bar": meas},
        info={"clamped": cut},
    )
    r = command_pressures(log)
    assert r == {"setpoint_max_bar": 3.0, "clamped_samples": 2, "measured_max_bar": 3.02}
    assert isinstance(r["clamped_samples"], int)
    plain = command_pressures(RunLog(command={"p_sp_bar": sp}))
    assert plain["clamped_samples"] is None  # a policy that logs no clip
    assert np.isnan(plain["measured_max_bar"])  # no measured pressures recorded
    ok = {"setpoint_max_bar": 2.5, "clamped_samples": 0, "measured_max_bar": 2.6}
    old = {"setpoint_max_bar": 2.0, "clamped_samples": 0}  # a record from before the measured
    blind = {"setpoint_max_bar": 2.0, "clamped_samples": 0, "measured_max_bar": math.nan}
    recs = [{"pressure": r}, {"pressure": ok}, {"pressure": old}, {"pressure": blind}]
    s = pressure_summary([*recs, {"success": True}])
    assert s == {
        "setpoint_max_bar": 3.0,
        "measured_max_bar": 3.02,
        "clamped_samples": 2,
        "clamped_records": 1,
    }
    empty = pressure_summary([{}])
    assert empty["setpoint_max_bar"] is None and empty["measured_max_bar"] is None
    assert pressure_summary([{"pressure": blind}])["measured_max_bar"] is None  # no reading
