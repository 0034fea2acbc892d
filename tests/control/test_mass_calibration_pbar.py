"""The mass estimator's calibration per p̄ level (issue 13: the estimate forms at p̄ 1.0-1.2 bar,
above the single level the calibration used to hold at)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.backends.base import Vacuum
from softarm.control.mass_estimator import MassEstimator, MassEstimatorConfig
from softarm.pipeline.errors import RunFailedError
from softarm.pipeline.mass_calibration import pbar_levels
from softarm.tasks.policy_factory import _levels

MODEL = StandInModel()
LEVELS = {"pbar_levels_bar": (1.0, 1.2), "gains": (0.82, 0.77), "biases_nm": (0.018, -0.002)}


def test_calibration_is_interpolated_in_pbar_and_held_outside() -> None:
    c = MassEstimatorConfig(**LEVELS)  # type: ignore[arg-type]
    assert c.calibration_at(1.1) == pytest.approx((0.795, 0.008))
    assert c.calibration_at(1.0) == pytest.approx((0.82, 0.018))
    assert c.calibration_at(0.9) == pytest.approx((0.82, 0.018))
    assert c.calibration_at(1.3) == pytest.approx((0.77, -0.002))
    assert MassEstimatorConfig(gain=0.8, bias_nm=0.01).calibration_at(1.2) == (0.8, 0.01)


@pytest.mark.parametrize(
    "bad",
    [
        {"pbar_levels_bar": (1.0, 1.2), "gains": (0.8,), "biases_nm": (0.0, 0.0)},
        {"pbar_levels_bar": (1.2, 1.0), "gains": (0.8, 0.7), "biases_nm": (0.0, 0.0)},
    ],
)
def test_inconsistent_levels_are_refused(bad: dict) -> None:
    with pytest.raises(ValueError, match="pbar_levels_bar"):
        MassEstimatorConfig(**bad)


def _signals(est: MassEstimator, pbar: float) -> list:
    rng = np.random.default_rng(3)
    est.on_seal()
    out = []
    for n in range(40):
        th = (0.1 * np.sin(0.3 * n), 0.2 + 0.05 * np.cos(0.2 * n))
        p = 1.1 + 0.1 * rng.standard_normal(3)
        out.append(est.regressors(th, p, pbar))
    return out


def test_regressors_use_the_calibration_at_the_applied_pbar() -> None:
    # levels interpolated at p̄ 1.1 bar give the regression of a single (c, b) = (0.795, 0.008);
    # the lowest level's pair (the old single calibration) gives another one
    prior = (0.05, 0.35)
    lev = _signals(MassEstimator(MODEL, MassEstimatorConfig(**LEVELS), prior), 1.1)  # type: ignore[arg-type]
    mid = _signals(MassEstimator(MODEL, MassEstimatorConfig(gain=0.795, bias_nm=0.008), prior), 1.1)
    low = _signals(MassEstimator(MODEL, MassEstimatorConfig(gain=0.82, bias_nm=0.018), prior), 1.1)
    for (z, phi, r), (zm, phim, rm) in zip(lev, mid, strict=True):
        np.testing.assert_allclose(z, zm, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(phi, phim, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(r, rm, rtol=1e-12)
    assert abs(lev[-1][1][1] - low[-1][1][1]) > 0.01 * abs(low[-1][1][1])
    assert abs(lev[-1][0][1] - low[-1][0][1]) > 0.005


def _cycle(pbar: list[float], vacuum: list[Vacuum], carry_start: int) -> SimpleNamespace:
    traj = SimpleNamespace(
        pbar_bar=np.array(pbar), phase=lambda name: slice(carry_start, len(pbar))
    )
    return SimpleNamespace(trajectory=traj, vacuum=tuple(vacuum))


def test_levels_span_the_planned_pbar_while_the_estimator_is_active() -> None:
    # p̄ 1.3 before the vacuum and 1.4 in the carry lie outside the estimator's window
    pbar = [1.3, 1.0, 1.05, 1.2, 1.15, 1.4, 1.0]
    vac = [Vacuum.OFF, Vacuum.ON, Vacuum.ON, Vacuum.ON, Vacuum.ON, Vacuum.ON, Vacuum.EJECT]
    assert pbar_levels(_cycle(pbar, vac, 5)) == (1.0, 1.2)
    assert pbar_levels(_cycle([1.1] * 7, vac, 5)) == (1.1,)
    with pytest.raises(RunFailedError, match="no vacuum"):
        pbar_levels(_cycle(pbar, [Vacuum.OFF] * 7, 5))


def test_a_stored_single_level_calibration_still_loads() -> None:
    assert _levels({"gain": 0.8, "bias_nm": 0.01, "load_kg": 0.2}) == {}
    assert _levels(None) == {}
    stored = {"gain": 0.82, "pbar_bar": [1.0, 1.2], "gains": [0.82, 0.77], "biases_nm": [0, 0]}
    assert _levels(stored)["pbar_levels_bar"] == (1.0, 1.2)
