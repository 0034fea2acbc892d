"""Stepped-sine experiment on a known linear arm: the whole chain recovers the parameters."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from softarm.backends.base import Command, Measurement
from softarm.backends.fake import FakeBackend
from softarm.config import Arm, Identification
from softarm.experiments import stepped_sine as ss
from softarm.model.params import AXES, AxisParams
from softarm.simconfig import SimConfig, load_config
from softarm.sysid.csvdata import load_csv, write_csv
from softarm.sysid.pipeline import identify

NOISE_RAD = 1e-3
DROPOUT = 0.01
LEVELS = (1.0, 1.1, 1.2)
# Small design: 3 levels, 9 frequencies up to 6 Hz (ZOH aliasing at 50 Hz stays < 1e-3 relative,
# far below the ~0.5 % noise of a point), short rests. About 1500 s simulated per run.
FAST = [
    "experiments.identification.f_min_hz=0.5",
    "experiments.identification.f_max_hz=6",
    "experiments.identification.n_freq=9",
    "experiments.identification.gap_s=0.2",
    "experiments.identification.settle_s=0.5",
    "experiments.identification.delay_s=0",
    "experiments.identification.pbar_levels_bar=[1.0, 1.1, 1.2]",
]


def truth(pbar: float) -> AxisParams:
    """Known arm, linear in p̄ (resonance near 3 Hz, ζ ≈ 0.2)."""
    return AxisParams(eta=2.0 + (pbar - 1.0), T=0.02, d=0.05, k=2.0 + 5.0 * (pbar - 1.0))


class LevelFake:
    """FakeBackend whose parameters follow p̄ (chosen at reset), with noise and dropouts."""

    def __init__(self, seed: int = 0, scale_beta: float = 1.3) -> None:
        self.rng = np.random.default_rng(seed)
        self.scale_beta = scale_beta
        self.inner = FakeBackend(truth(1.0), truth(1.0))
        self.clock = self.inner.clock

    def beta_truth(self, pbar: float) -> AxisParams:
        p = truth(pbar)
        return AxisParams(p.eta * self.scale_beta, p.T, p.d, p.k)

    def _noisy(self, m: Measurement) -> Measurement:
        if self.rng.random() < DROPOUT:
            return Measurement(
                m.tick, m.time_s, m.frame, m.capture_time_s, math.nan, math.nan, False, m.p_bar
            )
        a, b = m.alpha_rad + NOISE_RAD * self.rng.standard_normal(2) * (1, 1)
        return Measurement(m.tick, m.time_s, m.frame, m.capture_time_s, a, b, True, m.p_bar)

    def reset(self, setpoints_bar: np.ndarray, settle_s: float = 2.0) -> Measurement:
        pb = float(np.min(setpoints_bar))
        self.inner = FakeBackend(truth(pb), self.beta_truth(pb), gravity_m_s2=9.81)
        return self._noisy(self.inner.reset(setpoints_bar, settle_s))

    def step(self, command: Command) -> Measurement:
        m = self.inner.step(command)
        m2 = self._noisy(m)
        if m2.valid:  # the β noise must not copy α's: redraw the β sample on the true β
            m2 = Measurement(
                m.tick,
                m.time_s,
                m.frame,
                m.capture_time_s,
                m2.alpha_rad,
                m.beta_rad + NOISE_RAD * self.rng.standard_normal(),
                True,
                m.p_bar,
            )
        return m2

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def cfg() -> SimConfig:
    return load_config(overrides=FAST)


@pytest.fixture(scope="module")
def recording(cfg: SimConfig) -> ss.Recording:
    ident = cfg.experiments.identification
    levels = ss.pbar_levels(ident, cfg.arm)
    return ss.run_stepped_sine(LevelFake(seed=1), ident, cfg.arm, cfg.safety, levels)


def _identify(cfg: SimConfig, segments: list) -> object:
    ident = cfg.experiments.identification
    kw = ss.estimate_kwargs(ident, cfg.timing.outer_rate_hz)
    return identify(segments, cfg.arm.link_mass_kg, cfg.arm.radius_m, **kw)


def test_experiment_shape_and_limits(cfg: SimConfig, recording: ss.Recording) -> None:
    ident = cfg.experiments.identification
    n_seg = 2 * len(LEVELS) * len(ss.design_for(ident, 50.0, math.inf, None, 1.0).segments)
    assert len(recording.segments) == n_seg
    for s in recording.segments:
        other = s.dp_beta_bar if s.excited == "alpha" else s.dp_alpha_bar
        assert np.all(other == 0.0)  # one sinusoid at a time
        amp = np.max(np.abs(s.input(s.excited)))
        # the largest sample of A sin(2π k / N_p) is at least A cos(π / N_p)
        low = ident.dp_amp_min_bar * math.cos(math.pi * s.freq_hz / 50.0)
        assert low - 1e-12 <= amp <= ident.dp_amp_max_bar + 1e-12
        assert s.pbar_bar in LEVELS
    log = recording.combined_log()
    assert np.max(log.command["p_sp_bar"]) <= cfg.safety.max_pressure_bar
    assert np.all(np.diff(log.time_s) > 0)  # one time base
    # the dropouts reach the segments as NaN
    assert any(np.isnan(s.alpha_rad).any() for s in recording.segments)
    # the amplitude schedule keeps the angle near the target (prior levels): within a factor 3
    later = [s for s in recording.segments if s.pbar_bar > LEVELS[0]]
    amp_deg = [
        np.degrees(
            np.nanmax(
                np.abs(s.output(s.excited)[s.t_s.size // 2 :] - np.nanmean(s.output(s.excited)))
            )
        )
        for s in later
    ]
    assert ident.target_amp_deg / 3 < np.median(amp_deg) < 3 * ident.target_amp_deg


def test_identification_recovers_the_known_arm(cfg: SimConfig, recording: ss.Recording) -> None:
    res = _identify(cfg, recording.segments)
    assert res.model is not None
    fake = LevelFake()
    for ax in AXES:
        for pb, fit in res.fits[ax].items():
            true = truth(pb) if ax == "alpha" else fake.beta_truth(pb)
            for n in ("eta", "T", "d", "k"):
                z = (getattr(fit.params, n) - getattr(true, n)) / getattr(fit.std, n)
                # 4σ over 24 checks: white noise only (the model structure is exact, aliasing is
                # < 1e-3 relative), so |z| > 4 has probability ~1.5e-3 overall.
                assert abs(z) < 4.0, (ax, pb, n, z)
            # χ²/ν consistent with noise: no model-error floor was needed
            assert fit.freq_hz.size == len(res.points[ax][pb])
        lv = res.summary[ax]["levels"]
        assert all(e["model_error_rel"] == 0.0 for e in lv)
        # held-out p̄: the LPV prediction within 3σ of the truth
        pb = 1.05
        true = truth(pb) if ax == "alpha" else fake.beta_truth(pb)
        pred, sd = res.model.axis_params(ax, pb), res.model.param_std(ax, pb)
        for n in ("eta", "T", "d", "k"):
            assert abs(getattr(pred, n) - getattr(true, n)) < 3 * getattr(sd, n), (ax, n)


def test_csv_export_reidentifies_to_the_same_model(
    cfg: SimConfig, recording: ss.Recording, tmp_path: Path
) -> None:
    path = tmp_path / "data.csv"
    write_csv(path, recording.segments)
    back = load_csv(path)
    assert len(back) == len(recording.segments)
    a = _identify(cfg, recording.segments).model
    b = _identify(cfg, back).model
    for ax in AXES:
        for pb in np.linspace(1.0, 1.2, 5):
            # dropped frames are left out of the file exactly as the estimator leaves them out;
            # the angles' deg/rad round trip changes last digits only, and the fit converges to
            # ~1e-12, so 1e-8 leaves room for the optimiser's path
            pa, pb_ = a.axis_params(ax, pb), b.axis_params(ax, pb)
            for n in ("eta", "T", "d", "k"):
                assert getattr(pb_, n) == pytest.approx(getattr(pa, n), rel=1e-8), (ax, pb, n)


def test_pressure_limit_caps_the_amplitude() -> None:
    # ξ for α: max bellows pressure p̄ + 2A/√3; for β: p̄ + A.
    assert ss.amplitude_limit_bar("alpha", 1.0, 2.0) == pytest.approx(math.sqrt(3) / 2)
    assert ss.amplitude_limit_bar("beta", 1.0, 2.0) == pytest.approx(1.0)
    cfg = load_config(overrides=["experiments.identification.dp_amp_min_bar=0.2"])
    with pytest.raises(ValueError, match="dp_amp_min_bar"):
        ss.design_for(cfg.experiments.identification, 50.0, 0.1, None, 1.0)


def test_levels_outside_the_range_are_refused() -> None:
    """The experiment refuses them too (the config refuses them at load: tests/test_config)."""
    ident = Identification(pbar_levels_bar=(0.5, 1.1))
    with pytest.raises(ValueError, match="pbar_range_bar"):
        ss.pbar_levels(ident, Arm())
