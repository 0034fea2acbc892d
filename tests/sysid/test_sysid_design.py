"""Stepped-sine design and the settling rule on a lightly damped plant."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.model.discretize import discrete_frf, zoh
from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.design import SteppedSineSpec
from softarm.sysid.estimator import correlate

J = 0.01
# zeta = d / (2 sqrt(k J)) = 0.02 / (2 * 0.1414) ~ 0.07, decay rate d / (2J) = 1 1/s.
LIGHT = AxisParams(eta=0.5, T=0.03, d=0.02, k=2.0)


def test_frequencies_snapped_to_integer_periods() -> None:
    d = SteppedSineSpec(fs_hz=50.0, f_min_hz=0.3, f_max_hz=12.0).build()
    for s in d.segments:
        assert d.fs_hz / s.freq_hz == pytest.approx(s.samples_per_period, rel=1e-12)
        assert s.n_settle_periods == 4 and s.n_measure_periods == 6
    assert np.all(np.diff(d.freqs_hz) > 0)
    t, u = d.segment_input(0)
    assert t.size == d.segments[0].n_samples
    assert np.max(np.abs(u)) <= d.segments[0].amplitude_bar


def test_settling_and_amplitude_schedule_from_prior() -> None:
    spec = SteppedSineSpec(
        fs_hz=200.0, prior=LIGHT, inertia_kg_m2=J, target_amp_rad=0.05, dp_amp_max_bar=0.5
    )
    d = spec.build()
    sigma = spec.slowest_decay_rate()
    assert sigma == pytest.approx(LIGHT.d / (2 * J), rel=1e-6)
    total = 0.0
    for s in d.segments:
        assert s.n_settle_periods == max(4, int(np.ceil(5 * s.freq_hz / sigma - 1e-9)))
        gain = abs(complex(lti.frf(LIGHT, J, 2j * np.pi * s.freq_hz)))
        assert s.amplitude_bar == pytest.approx(np.clip(0.05 / gain, 0.05, 0.5))
        total += s.n_samples / 200.0
    assert d.duration_s() == pytest.approx(total)
    assert d.duration_s(gap_s=1.0) == pytest.approx(total + len(d.segments) - 1)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"fs_hz": -1.0}, "fs_hz"),
        ({"fs_hz": 50.0, "f_max_hz": 20.0}, "f_max_hz must be in (0.0, 12.5]"),
        ({"fs_hz": 50.0, "f_min_hz": 0.0}, "f_min_hz"),
        ({"fs_hz": 50.0, "n_periods": 5}, "n_periods must be in [6,"),
        ({"fs_hz": 50.0, "dp_amp_min_bar": 1.0}, "dp_amp_min_bar"),
        ({"fs_hz": 50.0, "prior": LIGHT}, "inertia_kg_m2"),
        ({"fs_hz": 50.0, "target_amp_rad": 0.1}, "target_amp_rad"),
    ],
)
def test_invalid_design_names_field_and_range(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field.replace("(", r"\(").replace("[", r"\[")):
        SteppedSineSpec(**kwargs)


def test_lightly_damped_drift_flag_and_settling_rule() -> None:
    fs = 200.0
    d = SteppedSineSpec(fs_hz=fs, prior=LIGHT, inertia_kg_m2=J, f_max_hz=12.0).build()
    ad, bd, cd, dd = zoh(*lti.state_space(LIGHT, J), 1 / fs)
    n_big = 0
    for i, s in enumerate(d.segments):
        _, u = d.segment_input(i)
        y = lti.simulate_zoh(LIGHT, J, u, 1 / fs)
        g_true = complex(discrete_frf(ad, bd, cd, dd, s.freq_hz, 1 / fs))
        # Paper's rule: 10 periods, discard 4 (use the tail of the long record: first 10 periods).
        n10 = 10 * s.samples_per_period
        naive = correlate(u[:n10], y[:n10], fs, s.freq_hz, n_discard_periods=4)
        err_naive = abs(naive.G - g_true) / abs(g_true)
        if err_naive > 1e-2:
            n_big += 1
            assert naive.diagnostics.drift_flag, f"no drift flag at {s.freq_hz} Hz"
        ruled = correlate(u, y, fs, s.freq_hz, n_discard_periods=s.n_settle_periods)
        assert abs(ruled.G - g_true) / abs(g_true) < 1e-2
    # The naive rule must actually fail somewhere, or the test proves nothing.
    assert n_big >= 3
