"""The kept correction judged also by the measured landing (``tasks.keep_landing``)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from softarm.config import StackConfig
from softarm.tasks import keep_landing as kl
from softarm.tasks.eject_schedule import EjectModel, landing_offset, spread_impulses
from softarm.tasks.pick_and_place_run import keeps_mean
from softarm.tasks.policy_factory import eject_model

# Recorded joint learnings at seed 0 (34 iterations each, 0.2 kg, the nominal release pose):
# (driver score = error norm, measured landing residual y, z [mm]) per iteration, from
# RUN/joint/learning/manifest.jsonl and RUN/joint/iterations.jsonl (``mass.eject_residual_m``).
# The twin's score of these iterations is not part of the data.
MOCAP_100HZ_10MS = [
    (0.26254, -0.67, -0.17), (0.25270, -9.10, -4.47), (0.22729, -7.11, -3.08),
    (0.21479, -11.64, -5.63), (0.22131, -11.94, -5.46), (0.25464, -16.99, -8.20),
    (0.23772, -14.44, -7.36), (0.20515, -7.47, -5.27), (0.20821, -5.43, -4.39),
    (0.20227, -12.55, -7.07), (0.20047, -30.89, -16.13), (0.15280, -29.40, -13.41),
    (0.23506, -10.20, -4.45), (0.19238, -1.00, 0.04), (0.19865, -5.97, -2.89),
    (0.24383, -7.67, -3.60), (0.21103, -12.28, -6.87), (0.20339, -11.02, -5.73),
    (0.18423, -13.29, -6.55), (0.19444, -14.42, -7.44), (0.19225, -18.02, -8.45),
    (0.18533, -21.39, -10.52), (0.27725, -12.25, -6.28), (0.21521, -8.03, -4.40),
    (0.18942, -4.40, -2.43), (0.20023, -8.20, -4.10), (0.19439, -19.03, -9.61),
    (0.19065, -18.86, -9.39), (0.19231, -13.94, -6.54), (0.19407, -11.34, -5.39),
    (0.18586, -7.68, -3.96), (0.18495, -13.38, -6.90), (0.20005, -11.70, -5.62),
    (0.18040, -15.89, -7.82),
]  # fmt: skip
DEFAULT_ARM = [
    (0.24412, -0.89, -0.74), (0.23413, -0.05, 0.17), (0.20890, -9.04, -4.44),
    (0.22566, -3.89, -2.12), (0.19879, -8.14, -4.27), (0.21060, -5.94, -3.60),
    (0.19622, -5.63, -3.38), (0.19197, -8.91, -5.41), (0.18474, -7.59, -3.17),
    (0.18909, -11.55, -5.69), (0.18112, -8.44, -3.90), (0.17402, -1.43, -0.22),
    (0.21095, -6.35, -2.91), (0.18721, -8.04, -4.10), (0.19171, -8.30, -4.42),
    (0.21759, -10.30, -5.47), (0.18114, -6.27, -2.85), (0.19730, -6.26, -2.82),
    (0.19792, -6.51, -2.50), (0.18957, -7.57, -3.70), (0.17891, -6.53, -2.97),
    (0.17175, -9.13, -4.40), (0.25018, -2.12, -1.28), (0.22891, -5.63, -3.18),
    (0.22662, -12.53, -7.48), (0.19618, 0.52, 1.13), (0.19767, -17.39, -7.51),
    (0.18543, -2.20, -0.99), (0.18298, -3.19, -1.71), (0.17979, -4.35, -2.15),
    (0.17959, -4.08, -1.51), (0.17974, -7.21, -3.57), (0.17552, -10.58, -5.15),
    (0.17270, -8.13, -3.69),
]  # fmt: skip


class _Model:
    radius_m, gravity_m_s2 = 0.3479, 9.81  # an identified model's R0 and g


def _em() -> EjectModel:
    return eject_model(StackConfig(), _Model())


class _NoJudgement(dict[str, Any]):
    """A trial record whose twin judgement raises when read."""

    JUDGEMENT = ("truth", "success", "cause", "landing_offset_m", "score_source")

    def __getitem__(self, key: str) -> Any:
        if key in self.JUDGEMENT:
            raise AssertionError(f"the rule read the twin's {key!r}")
        return super().__getitem__(key)

    def get(self, key: str, default: Any = None) -> Any:
        return self[key] if key in self else default

    def __iter__(self) -> Iterator[str]:
        raise AssertionError("the rule iterated over the whole record")


def _records(rows: list[tuple[float, float, float]]) -> list[Mapping[str, Any]]:
    return [
        _NoJudgement(
            iteration=j,
            mass={
                "eject_residual_m": [ry * 1e-3, rz * 1e-3],
                "scheduled_at_eject_kg": 0.2,
                "sigma_at_eject_kg": 0.005,
                "eject_offset_deg": [0.0, 0.0],
                "eject_release_rate_deg_s": 0.0,
            },
            success=False,  # the twin's verdict: must not matter
            cause="missed_box",
            truth={"landing_offset_m": [9.9, 9.9]},
        )
        for j, (_, ry, rz) in enumerate(rows)
    ]


def _choice(rows: list[tuple[float, float, float]]) -> tuple[int | None, str, dict[int, Any]]:
    em = _em()
    table = kl.landing_table(em, _records(rows))
    scores = {j + 1: s for j, (s, _, _) in enumerate(rows)}
    best = min(scores, key=lambda k: scores[k])
    k, rule = kl.choose(scores, table, em.target_m, best)
    return k, rule, table


def test_the_mocap_arm_keeps_a_landing_iteration_not_the_lowest_norm() -> None:
    """The recorded mocap100hz-10ms learning: the lowest norm is iteration 11 (trial 12), whose
    measured landing is 36 mm off; the rule keeps the lowest norm of those within the 20 mm
    target instead, iteration 30 (trial 31, 16.5 mm worst), without reading the twin's score."""
    k, rule, table = _choice(MOCAP_100HZ_10MS)
    w12 = table[12]
    assert w12 is not None and w12.worst_m > 0.03  # the lowest norm lands out of the target
    assert (k, rule) == (31, kl.RULE_LANDS)
    w = table[31]
    assert w is not None and w.worst_m <= 0.02
    lands = [t for t, v in table.items() if v is not None and v.worst_m <= 0.02]
    assert min(MOCAP_100HZ_10MS[t - 1][0] for t in lands) == MOCAP_100HZ_10MS[30][0]


def test_the_default_arm_keeps_the_drivers_best() -> None:
    """The recorded default run: the lowest norm (trial 22) lands within the target, so the rule
    keeps the same correction as the driver (the default run is unchanged)."""
    k, rule, table = _choice(DEFAULT_ARM)
    assert (k, rule) == (22, kl.RULE_LANDS)
    w = table[22]
    assert w is not None and w.worst_m <= 0.02


def test_no_landing_within_target_keeps_the_closest_and_none_measured_the_best() -> None:
    rows = [(0.1, -40.0, 0.0), (0.3, -25.0, 0.0), (0.2, -30.0, 0.0)]
    assert _choice(rows)[:2] == (2, kl.RULE_CLOSEST)
    scores = {1: 0.3, 2: 0.1}
    assert kl.choose(scores, {1: None, 2: None}, 0.02, 2) == (2, kl.RULE_BEST)
    assert kl.choose(scores, {}, 0.02, 2) == (2, kl.RULE_BEST)


def test_a_trial_the_driver_did_not_judge_is_never_kept() -> None:
    """Only judged trials (valid, not failed: they have a score) are candidates."""
    em = _em()
    table = kl.landing_table(em, _records([(0.1, 0.0, 0.0), (0.2, 0.0, 0.0)]))
    assert kl.choose({2: 0.2}, table, em.target_m, 2) == (2, kl.RULE_LANDS)


def test_the_measured_landing_is_the_schedules_worst_plus_the_residual() -> None:
    """With a zero residual the judge's worst landing is the schedule's own worst over the
    impulse spread at the planned pose; a residual shifts every landing by itself."""
    em = _em()
    m = 0.2
    lands = [landing_offset(em, m, 0.0, 0.0, i) for i in spread_impulses(em, m)]
    want = max(max(abs(y), abs(z)) for y, z in lands)
    rec = _records([(0.1, 0.0, 0.0)])[0]
    w0 = kl.measured_landing(em, rec)
    assert w0 is not None and w0.worst_m == pytest.approx(want, rel=1e-12)
    y0, z0 = landing_offset(em, m, 0.0, 0.0, em.impulse_ns)
    assert (w0.y_m, w0.z_m) == pytest.approx((y0, z0), rel=1e-12)
    w1 = kl.measured_landing(em, _records([(0.1, -10.0, 3.0)])[0])
    assert w1 is not None and (w1.y_m, w1.z_m) == pytest.approx((y0 - 0.010, z0 + 0.003))
    assert kl.measured_landing(em, _NoJudgement(iteration=0, mass={})) is None


def test_sigma_widens_the_spread_only_when_asked() -> None:
    em = _em()
    rec = _records([(0.1, -5.0, 0.0)])[0]
    a, b = kl.measured_landing(em, rec), kl.measured_landing(em, rec, use_sigma=True)
    assert a is not None and b is not None and b.worst_m > a.worst_m


def test_auto_keeps_by_landing_for_a_known_object() -> None:
    assert keeps_mean("auto", False) is False and keeps_mean("best_landing", True) is False
    StackConfig.model_validate({"pick_and_place": {"joint_keep": "best_landing"}})


def test_the_kept_correction_is_the_one_that_trial_ran(tmp_path: Path) -> None:
    """The pipeline's choice hands over the correction the chosen trial ran (state of the trial
    before it), and the driver's own best when the rule chooses the driver's best."""
    from softarm.ilc import DriverConfig, LearningDriver, TrialOutcome
    from softarm.tasks.pick_and_place_run import _landing_choice
    from tests.ilc.test_ilc_driver_best import axis

    prob, P = axis()
    inputs: list[np.ndarray] = []

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        inputs.append(u["a"].copy())
        return TrialOutcome({"a": P @ u["a"]})

    warm = {"a": np.full(prob.solver.n, 0.01)}
    d = LearningDriver(
        {"a": prob}, trial, tmp_path, DriverConfig(5), None,
        override_certificate=True, initial_correction=warm,
    )  # fmt: skip
    d.run()
    best = d.state.best_trial
    assert best is not None
    other = 1 if best != 1 else 2
    far = kl.Landing(0.05, 0.0, 0.05)
    near = kl.Landing(0.0, 0.0, 0.001)
    lowest = StackConfig.model_validate({"pick_and_place": {"joint_keep": "best_landing"}})
    landings = {k: (near if k == other else far) for k in range(1, 6)}
    k, corr, rule = _landing_choice(tmp_path, d.state, d, warm, landings, lowest)
    assert (k, rule) == (other, kl.RULE_LANDS)
    assert np.array_equal(corr["a"], inputs[other - 1])
    landings = {k: near for k in range(1, 6)}
    k, corr, _ = _landing_choice(tmp_path, d.state, d, warm, landings, lowest)
    assert k == best and np.array_equal(corr["a"], d.best_correction["a"])
    # the default (auto with the decreasing step): the last landing trial, with what it ran
    landings = {k: (far if k == 5 else near) for k in range(1, 6)}
    k, corr, rule = _landing_choice(tmp_path, d.state, d, warm, landings, StackConfig())
    assert (k, rule) == (4, kl.RULE_LAST) and np.array_equal(corr["a"], inputs[3])


def test_with_the_decreasing_step_the_last_landing_beats_a_lucky_low_score() -> None:
    """The campaign's relearn/gain-30 learning in miniature: an early trial with an outlying low
    score lands, and so do the later ones; the lowest-score rule keeps the outlier, the
    last-landing rule the latest landing trial; no landing within target still falls back to
    the closest."""
    em = _em()
    rows = [(0.32, 0.0, 0.0), (0.17, 0.0, 0.0), (0.25, 0.0, 0.0), (0.22, 0.0, 0.0), (0.23, -40, 0)]
    table = kl.landing_table(em, _records(rows))
    scores = {j + 1: r[0] for j, r in enumerate(rows)}
    assert kl.choose(scores, table, em.target_m, 2) == (2, kl.RULE_LANDS)
    assert kl.choose(scores, table, em.target_m, 2, last=True) == (4, kl.RULE_LAST)
    far = kl.landing_table(em, _records([(0.1, -40.0, 0.0), (0.2, -25.0, 0.0)]))
    assert kl.choose({1: 0.1, 2: 0.2}, far, em.target_m, 1, last=True) == (
        2,
        kl.RULE_CLOSEST_LATE,
    )


def test_with_the_decreasing_step_an_early_landing_is_not_kept() -> None:
    """The relearn/valve-30 learning in miniature: only the early (transient) trials land within
    the target; the rule keeps the closest landing of the last half, not an early trial."""
    em = _em()
    rows = [(0.4, 0.0, 0.0), (0.3, 0.0, 0.0), (0.25, -40, 0), (0.22, -30, 0), (0.2, -35, 0)]
    table = kl.landing_table(em, _records(rows))
    scores = {j + 1: r[0] for j, r in enumerate(rows)}
    assert kl.choose(scores, table, em.target_m, 5, last=True) == (4, kl.RULE_CLOSEST_LATE)
    assert kl.choose(scores, table, em.target_m, 5) == (2, kl.RULE_LANDS)


def test_a_plan_that_cannot_reach_the_target_is_judged_against_its_own_worst() -> None:
    """A 0.05 kg object without the swing and with the box's width unknown (the rim bound
    everywhere): no static pose reaches the 20 mm target, so the plan's own worst landing is the
    threshold: the plan's landing passes it, 20 mm further out fails."""
    import dataclasses
    import math

    from softarm.tasks.eject_schedule import eject_offset

    em = dataclasses.replace(_em(), box_halfwidth_m=None)
    m = 0.05
    da, db = eject_offset(em, m)
    rec = _records([(0.1, 0.0, 0.0)])[0]
    rec["mass"] |= {
        "scheduled_at_eject_kg": m,
        "eject_offset_deg": [math.degrees(da), math.degrees(db)],
    }
    w = kl.measured_landing(em, rec)
    assert w is not None and w.planned_worst_m > em.target_m  # the plan misses the target
    assert w.worst_m == pytest.approx(w.planned_worst_m, rel=1e-12) and w.lands(em.target_m)
    rec["mass"]["eject_residual_m"] = [0.0, 0.02]
    w3 = kl.measured_landing(em, rec)
    assert w3 is not None and not w3.lands(em.target_m)
