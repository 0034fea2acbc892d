"""The decreasing step of the driver (``DriverConfig.step_decay_start``): a Robbins–Monro step
that averages the non-repetitive error out of the correction instead of copying the last
trial's (:func:`softarm.ilc.driver.step_size`)."""

from __future__ import annotations

from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from softarm.ilc import (
    AxisProblem,
    DriverConfig,
    ILCWeights,
    LearningDriver,
    NormOptimalILC,
    TrialOutcome,
    closed_loop_example,
    lifted_matrix,
)
from softarm.ilc.driver import step_size

N, DT, TRIALS = 40, 0.02, 40


def test_step_size_is_one_before_the_start_then_harmonic() -> None:
    assert step_size(7, None, 2.0) == 1.0
    assert [step_size(j, 5, 2.0) for j in range(5)] == [1.0] * 5
    g = [step_size(j, 5, 2.0) for j in range(5, 200)]
    assert g[0] == pytest.approx(2.0 / 3.0) and g[1] == pytest.approx(0.5)
    assert all(a > b for a, b in pairwise(g))
    # Σγ diverges (harmonic: the repetitive error is still driven out), Σγ² stays bounded
    assert sum(g) > 2.0 * np.log(len(g)) - 2.0 and sum(x * x for x in g) < 4.0


def test_bad_decay_settings_name_the_field() -> None:
    with pytest.raises(ValueError, match="step_decay_trials"):
        DriverConfig(4, step_decay_start=2, step_decay_trials=0.0)
    with pytest.raises(ValueError, match="step_decay_start"):
        DriverConfig(4, step_decay_start=-1)


def _run(tmp: Path, sigma: float, seed: int, start: int | None) -> tuple[float, list[float]]:
    """Learn a 20° bump through a lifted plant whose output carries white noise σ [rad];
    returns the repetitive error of the final correction, ‖r − P u‖ (noise-free), and the
    noise-free error norm of the correction every trial ran."""
    sys = closed_loop_example(20.0, 0.05, DT)
    w = ILCWeights.create(N, DT, 1.0, 1e-4, 0.0)
    ref = np.radians(20.0) * np.sin(np.linspace(0, np.pi, N)) ** 2
    P = lifted_matrix(sys, N)
    rng = np.random.default_rng(seed)
    clean: list[float] = []

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        clean.append(float(np.linalg.norm(ref - P @ u["a"])))
        return TrialOutcome({"a": P @ u["a"] + sigma * rng.standard_normal(N)})

    cfg = DriverConfig(TRIALS, step_decay_start=start, step_decay_trials=2.0)
    prob = AxisProblem(ref, NormOptimalILC.from_system(sys, w))
    d = LearningDriver({"a": prob}, trial, tmp, cfg, None, override_certificate=True)
    d.run()
    return float(np.linalg.norm(ref - P @ d.corrections["a"])), clean


def test_decay_averages_the_noise_out_of_the_correction(tmp_path: Path) -> None:
    """Near-inverse learning with a full step copies the last trial's noise into the correction:
    its repetitive error is of the order of the noise itself, σ√N (0.78 σ√N over 200 seeds: the
    learning passes the noise only where it inverts the plant). With the step
    n0/(n0 + j − j0 + 1) from j0 = 5 the correction averages the trials after j0 instead; over 200
    seeds the RMS repetitive error is 0.52 × the full step's (groups of 20 seeds: 0.42–0.70, σ of a
    group ≈ 0.07). The test asks, on 20 seeds, for the ratio below 0.8 (4 σ above the mean) and
    for the full step's error between 0.5 and 1.1 σ√N (groups of 20: 0.69–0.92)."""
    sigma = np.radians(0.3)
    full = np.array([_run(tmp_path / f"f{s}", sigma, s, None)[0] for s in range(20)])
    decay = np.array([_run(tmp_path / f"d{s}", sigma, s, 5)[0] for s in range(20)])
    rms_full, rms_decay = np.sqrt(np.mean(full**2)), np.sqrt(np.mean(decay**2))
    assert 0.5 < rms_full / (sigma * np.sqrt(N)) < 1.1
    assert rms_decay < 0.8 * rms_full


def test_decay_keeps_the_noise_free_learning_monotone(tmp_path: Path) -> None:
    """No noise: the damped map (1 − γ) I + γ (I − L G) of a monotone law is monotone, so the
    error of every trial from j0 on is at most the one before, and the learning still ends far
    below where it started."""
    _, clean = _run(tmp_path, 0.0, 0, 5)
    assert all(b <= a * (1 + 1e-9) for a, b in pairwise(clean[5:]))
    assert clean[-1] < 1e-3 * clean[0]
