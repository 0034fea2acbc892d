"""Fits of all levels of an axis: one model-error floor, one frequency set, resonance protected."""

from __future__ import annotations

import numpy as np
from tests.sysid.test_sysid_fit import TRUE, J

from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.estimator import Diagnostics, FrequencyPoint
from softarm.sysid.levels import fit_levels
from softarm.sysid.pipeline import fit_with_model_error

FREQS = np.geomspace(0.3, 12.0, 20)  # resonance of TRUE near 2.4 Hz
DIAG = Diagnostics(0.0, False, 0.0, 0.0, np.inf, 0.0, 0.0)
LEVELS = (1.0, 1.05, 1.1, 1.15, 1.2)
NOISE_REL = 0.005  # complex std of a point relative to |G|


def _truth(pb: float) -> AxisParams:
    return AxisParams(TRUE.eta, TRUE.T, TRUE.d, TRUE.k * (1.0 + 2.0 * (pb - 1.0)))


def _levels(rng: np.random.Generator, bump: float) -> dict[float, list[FrequencyPoint]]:
    """Known arm; the top three frequencies carry an unmodelled rise ``1 + bump (f/f_top)^2``."""
    out = {}
    for pb in LEVELS:
        g = lti.frf(_truth(pb), J, 2j * np.pi * FREQS)
        g = g * np.where(FREQS > 8.0, 1.0 + bump * (FREQS / FREQS[-1]) ** 2, 1.0)
        sd = NOISE_REL * np.abs(g)
        noise = sd / np.sqrt(2) * (rng.standard_normal(g.size) + 1j * rng.standard_normal(g.size))
        out[pb] = [
            FrequencyPoint(float(f), complex(x), float(s**2), 6, DIAG)
            for f, x, s in zip(FREQS, g + noise, sd, strict=True)
        ]
    return out


def test_structural_misfit_is_dropped_from_every_level() -> None:
    pts = _levels(np.random.default_rng(3), bump=0.3)
    fits, eps, dropped = fit_levels(pts, J)
    top = [float(f"{f:.6g}") for f in FREQS[FREQS > 8.0]]
    assert dropped == top  # the three distorted frequencies, nothing else
    sets = {tuple(np.round(f.freq_hz, 9)) for f in fits.values()}
    assert len(sets) == 1  # one frequency set for all levels
    # what remains is the exact structure with known noise: no floor is needed
    assert eps == 0.0
    for pb, fit in fits.items():
        # noise 0.5 % per point over 17 points: parameter std < 1 %; 5 % would be a real bias
        assert abs(fit.params.k / _truth(pb).k - 1) < 0.05


def test_one_floor_per_axis_and_noise_only_data_is_untouched() -> None:
    pts = _levels(np.random.default_rng(4), bump=0.0)
    fits, eps, dropped = fit_levels(pts, J)
    assert eps == 0.0 and dropped == []  # the χ² of the exact structure is accepted
    pts = _levels(np.random.default_rng(5), bump=0.3)
    fits, eps, dropped = fit_levels(pts, J, model_error_rel=0.05)
    assert eps == 0.05 and dropped == []  # a fixed floor: nothing decided from the data
    assert all(len(f.freq_hz) == FREQS.size for f in fits.values())


def test_pooling_detects_what_single_levels_do_not() -> None:
    # A rise small enough that each level alone keeps it (per-level Bonferroni test) but the
    # same at all five levels: the pooled test removes it everywhere.
    pts = _levels(np.random.default_rng(6), bump=0.03)
    single = [len(fit_with_model_error(p, J)[0].freq_hz) for p in pts.values()]
    _, _, dropped = fit_levels(pts, J)
    assert FREQS.size in single  # some level alone keeps the distorted top frequencies
    assert set(dropped) >= {float(f"{f:.6g}") for f in FREQS[-2:]}


def test_the_resonance_is_never_dropped() -> None:
    pts = _levels(np.random.default_rng(7), bump=0.3)
    # distort everything from the resonance upwards: only frequencies beyond the first point
    # above the peak may go
    for plist in pts.values():
        for i, p in enumerate(plist):
            if p.freq_hz > 2.0:
                plist[i] = FrequencyPoint(p.freq_hz, p.G * 1.2, p.var, 6, DIAG)
    _, _, dropped = fit_levels(pts, J)
    peak = max((FREQS[int(np.argmax([abs(p.G) for p in plist])) + 1]) for plist in pts.values())
    assert all(f > peak for f in dropped)
