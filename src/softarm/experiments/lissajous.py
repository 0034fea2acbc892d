"""Decoupling validation (paper Sec. III-C, Fig. 3): Lissajous curves in the Delta Representation.

Open loop, no angle control: at fixed p̄ the decoupled inputs are

.. math::

    \\Delta p_\\alpha(t) = A_\\alpha \\sin(2\\pi f_\\alpha t),\\qquad
    \\Delta p_\\beta(t) = A_\\beta \\sin(2\\pi f_\\beta t + \\varphi),\\qquad
    f_\\beta / f_\\alpha = n / d

mapped by ξ to the three pressure setpoints and tracked by the pressure loops. The Lissajous
period is T_L = d / f_α. The first ``settle_periods`` are discarded.

Metrics
-------
cross-coupling
    Least-squares sinusoid fit of each measured angle at both input frequencies (plus a constant).
    ``alpha_from_beta`` = |α at f_β| / |β at f_β|: the share of the motion Δp_β causes that
    appears in α, relative to the motion it causes in β (0 for a perfectly decoupled arm);
    ``beta_from_alpha`` likewise. Needs f_α ≠ f_β and no common harmonics at low order.
repeatability
    Each recorded Lissajous period's angle path against the mean path over the periods: RMS and
    maximum deviation [deg].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.allocation import PAPER_GEOMETRY, BellowsGeometry, xi
from softarm.backends.base import Backend, Command, Measurement
from softarm.config import Lissajous
from softarm.runner import RunLog, run


@dataclass(frozen=True)
class LissajousSignal:
    """The open-loop input of the experiment (a Policy for the runner).

    ``geometry`` is the bellows placement the arm description states (ξ uses it).
    """

    spec: Lissajous
    geometry: BellowsGeometry = PAPER_GEOMETRY

    @property
    def f_alpha(self) -> float:
        return self.spec.base_freq_hz

    @property
    def f_beta(self) -> float:
        num, den = self.spec.ratio_beta_to_alpha
        return self.spec.base_freq_hz * num / den

    @property
    def period_s(self) -> float:
        """Lissajous period T_L = d / f_α [s]."""
        return self.spec.ratio_beta_to_alpha[1] / self.spec.base_freq_hz

    def inputs(self, t: NDArray[np.float64] | float) -> tuple[Any, Any]:
        """(Δp_α, Δp_β) at time t [bar]."""
        s = self.spec
        a = s.amplitude_alpha_bar * np.sin(2 * math.pi * self.f_alpha * np.asarray(t))
        b = s.amplitude_beta_bar * np.sin(
            2 * math.pi * self.f_beta * np.asarray(t) + math.radians(s.phase_deg)
        )
        return a, b

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        dpa, dpb = self.inputs(time_s)
        sp = xi(self.spec.pbar_bar, float(dpa), float(dpb), self.geometry)
        p = np.array(sp, dtype=float).reshape(3)
        return Command(p), {"dp_alpha_bar": float(dpa), "dp_beta_bar": float(dpb)}


def _fit_sines(t: NDArray[np.float64], y: NDArray[np.float64], freqs: list[float]) -> list[complex]:
    """Least-squares complex amplitudes of ``y`` at ``freqs`` (with a constant), NaN-aware."""
    ok = np.isfinite(y)
    cols = [np.ones(ok.sum())]
    for f in freqs:
        cols += [np.cos(2 * math.pi * f * t[ok]), np.sin(2 * math.pi * f * t[ok])]
    a = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(a, y[ok], rcond=None)
    return [complex(coef[1 + 2 * i], -coef[2 + 2 * i]) for i in range(len(freqs))]


def analyse(log: RunLog, signal: LissajousSignal, steps_per_period: int) -> dict[str, Any]:
    """Cross-coupling and repeatability metrics of a recorded Lissajous run."""
    skip = signal.spec.settle_periods * steps_per_period
    t = log.time_s[skip:]
    a = log.measured["alpha_rad"][skip:]
    b = log.measured["beta_rad"][skip:]
    fa, fb = signal.f_alpha, signal.f_beta
    a_fa, a_fb = _fit_sines(t, a, [fa, fb])
    b_fa, b_fb = _fit_sines(t, b, [fa, fb])
    n_per = len(t) // steps_per_period
    paths = np.stack(
        [
            np.column_stack([a, b])[i * steps_per_period : (i + 1) * steps_per_period]
            for i in range(n_per)
        ]
    )
    mean_path = np.nanmean(paths, axis=0)
    dev = np.degrees(np.linalg.norm(paths - mean_path, axis=2))
    return {
        "pbar_bar": signal.spec.pbar_bar,
        "f_alpha_hz": fa,
        "f_beta_hz": fb,
        "periods_analysed": n_per,
        "cross_coupling": {
            "alpha_from_beta": abs(a_fb) / abs(b_fb),
            "beta_from_alpha": abs(b_fa) / abs(a_fa),
        },
        "gain_deg_per_bar": {
            "alpha": math.degrees(abs(a_fa)) / signal.spec.amplitude_alpha_bar,
            "beta": math.degrees(abs(b_fb)) / signal.spec.amplitude_beta_bar,
        },
        "repeatability_deg": {
            "rms": float(np.sqrt(np.nanmean(dev**2))),
            "max": float(np.nanmax(dev)),
        },
        "valid_frames_fraction": float(np.mean(log.measured["valid"][skip:])),
        "paths_deg": np.degrees(paths),
    }


def run_lissajous(
    backend: Backend,
    spec: Lissajous,
    observer: Any = None,
    settle_s: float = 2.0,
    geometry: BellowsGeometry = PAPER_GEOMETRY,
) -> tuple[RunLog, dict[str, Any], LissajousSignal]:
    """Run the experiment on ``backend`` with the bellows placement ``geometry``; returns the
    log, the metrics and the signal."""
    sig = LissajousSignal(spec, geometry)
    rate = backend.clock.outer_rate_hz
    steps_per_period = round(sig.period_s * rate)
    if abs(steps_per_period - sig.period_s * rate) > 1e-9:
        raise ValueError(
            f"experiments.lissajous: the Lissajous period {sig.period_s} s must be an integer "
            f"number of outer steps at {rate} Hz"
        )
    n = steps_per_period * (spec.periods + spec.settle_periods)
    p0 = np.array(xi(spec.pbar_bar, 0.0, 0.0, geometry), dtype=float).reshape(3)
    log = run(backend, sig, n, p0, settle_s=settle_s, observer=observer)
    return log, analyse(log, sig, steps_per_period), sig
