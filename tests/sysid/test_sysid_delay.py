"""Transport delay from the phase: synthetic points of the paper's structure with a known τ."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.delay import compensate, estimate_transport_delay, resolve_transport_delay
from softarm.sysid.estimator import Diagnostics, FrequencyPoint

J = 0.0062  # (M/4) R0² with M = 0.2 kg, R0 = 0.348 m
FREQS = np.geomspace(0.3, 10.0, 20)
DIAG = Diagnostics(0.0, False, 0.0, 0.0, np.inf, 0.0, 0.0)
LEVELS = {1.0: AxisParams(8.0, 0.004, 0.15, 10.0), 1.2: AxisParams(8.2, 0.004, 0.15, 11.8)}


def _points(tau: float, rel_noise: float, seed: int = 0):
    """Both axes at two levels: G e^{-iωτ} with complex noise of relative std ``rel_noise``."""
    rng = np.random.default_rng(seed)
    out = {}
    for ax in ("alpha", "beta"):
        out[ax] = {}
        for pb, p in LEVELS.items():
            s = 2j * np.pi * FREQS
            g = lti.frf(p, J, s) * np.exp(-s * tau)
            sd = rel_noise * np.abs(g)
            g = g + sd / np.sqrt(2) * (
                rng.standard_normal(g.size) + 1j * rng.standard_normal(g.size)
            )
            out[ax][pb] = [
                FrequencyPoint(float(f), complex(x), float(max(v, 1e-30) ** 2), 6, DIAG)
                for f, x, v in zip(FREQS, g, sd, strict=True)
            ]
    return out


@pytest.mark.parametrize("tau", [0.1, 0.6, 1.0])
def test_delay_is_found_through_phase_wrapping(tau: float) -> None:
    """1 % noise: τ within 3 σ_τ of the truth, σ_τ below 2 ms (the phase at 10 Hz wraps up to ten
    times: a coarse-to-fine search, not an unwrapped slope)."""
    est = estimate_transport_delay(_points(tau, 0.01), J)
    assert est.std_s < 2e-3
    assert abs(est.delay_s - tau) < 3 * est.std_s + 1e-4
    assert est.chi2_ratio > 10


def test_no_delay_stays_zero_and_is_not_mistaken_for_the_lag() -> None:
    """Without a delay the estimate is within noise of 0: reported 0 below 2 σ_τ or half a 50 Hz
    hold period, and the lag T is not converted into a delay."""
    est = resolve_transport_delay(_points(0.0, 0.01), J, None, hold_rate_hz=50.0)
    assert est.delay_s == 0.0 and est.std_s == 0.0
    assert abs(est.estimate_s) < 3e-3


def test_stated_delay_and_compensation() -> None:
    pts = _points(0.25, 0.0)
    st = resolve_transport_delay(pts, J, 0.25)
    assert (st.delay_s, st.std_s, st.source) == (0.25, 0.0, "stated")
    back = compensate(pts, 0.25)["alpha"][1.0]
    want = lti.frf(LEVELS[1.0], J, 2j * np.pi * FREQS)
    np.testing.assert_allclose([p.G for p in back], want, rtol=1e-12)
    with pytest.raises(ValueError, match="transport_delay_s"):
        resolve_transport_delay(pts, J, -0.1)
