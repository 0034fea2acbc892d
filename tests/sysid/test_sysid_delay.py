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


# The twin's stepped sine (0.3-10 Hz, 20 points) and a twin-like FRF: the paper's structure with
# J = (M/4) R0² of the twin, times a 3 % creep (a gain that falls by ~2 % from 0.3 to 0.8 Hz,
# as the twin's viscoelastic bellows do) and the 20 Hz link mode (+33 % at 10 Hz).
TWIN_J = 0.0060517205
TWIN_FREQS = np.array([0.2994, 0.3597, 0.4348, 0.5208, 0.625, 0.7576, 0.9091, 1.087, 1.3158,
                       1.5625, 1.9231, 2.2727, 2.7778, 3.3333, 3.8462, 5.0, 5.5556, 7.1429, 8.3333,
                       10.0])  # fmt: skip


def _twin_like(tau: float, creep: float = 0.03) -> dict:
    r"""Both axes at 1.0 and 1.2 bar: :math:`G_3 (1 + c/(1 + 0.3 s))/(1 + c)\,
    \omega_l^2/(s^2 + 0.1 \omega_l s + \omega_l^2)\, e^{-s\tau}`, 0.2 % noise variances."""
    out: dict = {}
    s = 2j * np.pi * TWIN_FREQS
    wl = 2 * np.pi * 20.0
    for ax in ("alpha", "beta"):
        out[ax] = {}
        for pb, k in ((1.0, 8.9), (1.2, 9.8)):
            g = (lti.frf(AxisParams(8.2 * k / 8.9, 0.003, 0.136, k), TWIN_J, s)
                 * (1 + creep / (1 + 0.3 * s)) / (1 + creep)
                 * wl**2 / (s**2 + 0.1 * wl * s + wl**2) * np.exp(-s * tau))  # fmt: skip
            out[ax][pb] = [
                FrequencyPoint(float(f), complex(x), float((2e-3 * abs(x)) ** 2), 6, DIAG)
                for f, x in zip(TWIN_FREQS, g, strict=True)
            ]
    return out


def test_twin_like_creep_does_not_alias_the_delay() -> None:
    """A 37 ms delay (the twin's 30 ms line and its ~7 ms dead time) with the twin's creep: no
    physical linear fit exists near the true τ on the points below 1 Hz, only at aliases near
    τ_max = 0.75/f_min = 2.5 s. The old coarse-to-fine search, which started on those points
    and stayed within ±2 coarse steps, returned 2.44 s; the full-band grid finds the delay
    (the link mode biases it by ~6 ms, as on the twin)."""
    est = estimate_transport_delay(_twin_like(0.037), TWIN_J)
    assert abs(est.delay_s - 0.037) < 0.01, est
    assert est.std_s < 2e-3 and est.chi2_ratio > 2


def test_candidate_windows_extend_over_unphysical_grid_points() -> None:
    """A grid point without a physical linear fit (inf) is no evidence against τ: the window of
    a neighbouring minimum covers it; without any finite cost the whole grid is scanned."""
    from softarm.sysid.delay import MAX_WINDOW_STEPS, _candidate_windows

    inf = np.inf
    costs = np.array([5.0, 3.0, 4.0, inf, inf, 2.0, inf, 9.0, 1.0, 8.0])
    assert _candidate_windows(costs) == [(7, 9), (2, 7), (0, 2)]
    assert _candidate_windows(np.full(5, inf)) == [(0, 4)]
    long = np.concatenate([[1.0], np.full(20, inf), [2.0]])
    assert _candidate_windows(long)[0] == (0, MAX_WINDOW_STEPS)
