"""The trials' own landing residual refining the learnt one (tasks.eject_landing)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import pytest

from softarm.tasks.eject_landing import LandingResidual, UpdatedLandingResidual

H = 0.0375  # the prior's (hi − lo)/8 for 0.05–0.35 kg
# the learning's samples: scattered, +20 mm around 0.12 kg, −20 mm around 0.3 kg
BASE = LandingResidual(
    (0.06, 0.11, 0.12, 0.14, 0.28, 0.30, 0.33),
    (0.010, 0.024, 0.018, 0.027, -0.021, -0.040, -0.030),
    (0.005, 0.012, 0.009, 0.013, -0.012, -0.020, -0.015),
    H,
)


class _Record(Mapping[str, Any]):
    """A trial record whose twin judgement (``success``, ``cause``, ``truth``,
    ``landing_offset_m``) raises if read: the refinement uses the stack's measurements only."""

    def __init__(self, m: float, ry: float, rz: float, failed: bool = False) -> None:
        self._d: dict[str, Any] = {
            "mass": {"estimate_at_eject_kg": m, "eject_residual_m": [ry, rz]},
            "measured": {"deviation": "lost" if failed else None},
        }

    def __getitem__(self, k: str) -> Any:
        if k in ("success", "cause", "truth", "landing_offset_m"):
            raise AssertionError(f"the twin's judgement {k!r} was read")
        return self._d[k]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)


def test_without_trials_it_is_the_learnt_residual() -> None:
    u = UpdatedLandingResidual(BASE)
    for m in (0.05, 0.125, 0.2, 0.35):
        assert u(m) == BASE(m)
    assert u.added == 0


def test_trials_at_a_mass_take_over_there_and_not_far_away() -> None:
    u = UpdatedLandingResidual(BASE)
    for _ in range(8):
        u.add(_Record(0.125, 0.007, 0.004))
    ry, _ = u(0.125)
    # W_T = 8: r = (8 · 7 mm + r_L) / 9, within (r_L − 7 mm)/9 of the trials' 7 mm
    assert ry == pytest.approx((8 * 0.007 + BASE(0.125)[0]) / 9, abs=1e-12)
    assert abs(ry - 0.007) < abs(BASE(0.125)[0] - 0.007) / 8
    # 0.3 kg is 4.7 bandwidths away: W_T ≈ 1e-4, the learnt residual stands
    assert u(0.30)[0] == pytest.approx(BASE(0.30)[0], abs=1e-5)


def test_a_trial_measured_as_failed_or_without_a_residual_adds_nothing() -> None:
    u = UpdatedLandingResidual(BASE)
    u.add(_Record(0.125, 0.007, 0.004, failed=True))
    u.add({"mass": {"estimate_at_eject_kg": 0.125, "eject_residual_m": None}, "measured": {}})
    u.add({"mass": {"estimate_at_eject_kg": 0.125, "eject_residual_m": [float("nan"), 0.0]}})
    assert u.added == 0 and u(0.125) == BASE(0.125)


def test_rebuilt_from_the_manifest_it_plans_as_the_uninterrupted_run() -> None:
    recs = [_Record(0.1 + 0.02 * k, 0.01 - 0.002 * k, 0.005 - 0.001 * k) for k in range(6)]
    live = UpdatedLandingResidual(BASE)
    for r in recs:
        live.add(r)
    resumed = UpdatedLandingResidual(BASE, recs)
    for m in (0.05, 0.1, 0.15, 0.2, 0.3):
        assert resumed(m) == live(m)
    assert resumed.added == live.added == 6
