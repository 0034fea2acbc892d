r"""Stepped-sine experiment design.

One *segment* per frequency: :math:`\Delta p(t) = A_f \sin(2\pi f t)` [bar] on one axis, sampled at
:math:`f_s` (the rate at which the setpoint is applied through a zero-order hold), starting at
:math:`t = 0` of the segment. Each frequency is snapped to :math:`f = f_s / N_p` with an integer
number :math:`N_p \ge 4` of samples per period, so that the correlation estimator works on whole
periods without leakage.

Settling rule: of ``n_periods`` (paper: ten) per frequency, ``n_periods - n_discard_min`` (paper:
six) are measured; the periods discarded before them are

.. math::

    n_{settle} = \max\bigl(n_{discard,min},\ \lceil n_{decay}\, f / \sigma_{min} \rceil\bigr),

where :math:`\sigma_{min} = \min_i(-\operatorname{Re} s_i)` is the slowest decay rate of the prior
model's poles (:math:`\zeta\omega_n` of a lightly damped pair) and :math:`n_{decay} \approx 5`
decay times (transient down to :math:`e^{-5} \approx 0.7\,\%`). The total number of periods grows
accordingly at high frequency.

Amplitude schedule: with a prior,
:math:`A_f = \operatorname{clip}(\theta_{target} / |G_{prior}(i2\pi f)|, A_{min}, A_{max})`,
keeping the expected angle amplitude near ``target_amp_rad`` while the pressure stays within
limits; without a prior, :math:`A_f = A_{max}`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softarm.model.params import AxisParams
from softarm.sysid import lti

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SineSegment:
    """One frequency of the stepped sine.

    Attributes
    ----------
    freq_hz : float
        Snapped excitation frequency :math:`f_s / N_p` [Hz].
    samples_per_period : int
        :math:`N_p`.
    n_settle_periods : int
        Leading periods to discard.
    n_measure_periods : int
        Periods to average.
    amplitude_bar : float
        Δp amplitude [bar].
    """

    freq_hz: float
    samples_per_period: int
    n_settle_periods: int
    n_measure_periods: int
    amplitude_bar: float

    @property
    def n_periods(self) -> int:
        """Total periods applied."""
        return self.n_settle_periods + self.n_measure_periods

    @property
    def n_samples(self) -> int:
        """Total samples of the segment."""
        return self.n_periods * self.samples_per_period

    def duration_s(self, fs_hz: float) -> float:
        """Duration [s] at sample rate ``fs_hz``."""
        return self.n_samples / fs_hz


@dataclass(frozen=True)
class SteppedSineDesign:
    """A designed experiment: sample rate and segments, lowest frequency first."""

    fs_hz: float
    segments: tuple[SineSegment, ...]

    @property
    def freqs_hz(self) -> FloatArray:
        """Snapped frequencies [Hz]."""
        return np.array([s.freq_hz for s in self.segments])

    def duration_s(self, gap_s: float = 0.0) -> float:
        """Estimated total duration [s], with ``gap_s`` of rest between segments."""
        total = sum(s.duration_s(self.fs_hz) for s in self.segments)
        return total + gap_s * max(len(self.segments) - 1, 0)

    def segment_input(self, index: int) -> tuple[FloatArray, FloatArray]:
        """``(t, dp)``: time [s] from the segment start and Δp [bar] of segment ``index``."""
        return segment_input(self.segments[index], self.fs_hz)


def segment_input(seg: SineSegment, fs_hz: float) -> tuple[FloatArray, FloatArray]:
    """Sample times ``t_k = k / f_s`` [s] and input ``A sin(2π f t_k)`` [bar] of one segment."""
    t = np.arange(seg.n_samples) / fs_hz
    return t, seg.amplitude_bar * np.sin(2 * np.pi * seg.freq_hz * t)


@dataclass(frozen=True)
class SteppedSineSpec:
    r"""Validated inputs of a stepped-sine design (build it with :meth:`build`).

    Attributes
    ----------
    fs_hz : float
        Rate at which the input is applied [Hz], > 0.
    f_min_hz, f_max_hz : float
        Frequency range [Hz], ``0 < f_min_hz <= f_max_hz <= fs_hz / 4`` (at least 4 samples/period).
    n_freq : int
        Number of log-spaced frequencies before snapping (duplicates after snapping are merged).
    n_periods : int
        Periods per frequency without extra settling (paper: 10).
    n_discard_min : int
        Minimum periods discarded (paper: 4); ``n_periods - n_discard_min >= 2`` are measured.
    n_decay : float
        Decay times :math:`1/\sigma_{min}` of the prior to discard (≈ 5).
    delay_s : float
        Known transport delay τ [s]: :math:`\lceil \tau f \rceil` more periods are discarded.
    dp_amp_min_bar, dp_amp_max_bar : float
        Bounds of the Δp amplitude [bar], ``0 < min <= max``.
    prior : AxisParams, optional
        Prior model of the axis (for the settling rule and the amplitude schedule).
    inertia_kg_m2 : float, optional
        Inertia J of the prior [kg·m²]; required with ``prior``.
    target_amp_rad : float, optional
        Desired angle amplitude [rad] for the schedule; requires ``prior``.
    """

    fs_hz: float
    f_min_hz: float = 0.3
    f_max_hz: float = 12.0
    n_freq: int = 20
    n_periods: int = 10
    n_discard_min: int = 4
    n_decay: float = 5.0
    delay_s: float = 0.0
    dp_amp_min_bar: float = 0.05
    dp_amp_max_bar: float = 0.5
    prior: AxisParams | None = None
    inertia_kg_m2: float | None = None
    target_amp_rad: float | None = None

    def __post_init__(self) -> None:
        _check("fs_hz", self.fs_hz, 0.0, math.inf, lo_open=True)
        _check("f_max_hz", self.f_max_hz, 0.0, self.fs_hz / 4, lo_open=True)
        _check("f_min_hz", self.f_min_hz, 0.0, self.f_max_hz, lo_open=True)
        _check("n_freq", self.n_freq, 1, 10_000)
        _check("n_discard_min", self.n_discard_min, 0, 10_000)
        _check("n_periods", self.n_periods, self.n_discard_min + 2, 10_000)
        _check("n_decay", self.n_decay, 0.0, 100.0)
        _check("dp_amp_max_bar", self.dp_amp_max_bar, 0.0, math.inf, lo_open=True)
        _check("dp_amp_min_bar", self.dp_amp_min_bar, 0.0, self.dp_amp_max_bar, lo_open=True)
        if self.prior is not None:
            if self.inertia_kg_m2 is None:
                raise ValueError("inertia_kg_m2 is required with prior (allowed range: > 0)")
            _check("inertia_kg_m2", self.inertia_kg_m2, 0.0, math.inf, lo_open=True)
            for name in ("eta", "T", "d", "k"):
                _check(f"prior.{name}", getattr(self.prior, name), 0.0, math.inf, lo_open=True)
        if self.target_amp_rad is not None:
            if self.prior is None:
                raise ValueError("target_amp_rad requires a prior model (prior is None)")
            _check("target_amp_rad", self.target_amp_rad, 0.0, math.inf, lo_open=True)

    def slowest_decay_rate(self) -> float | None:
        r""":math:`\sigma_{min}` [1/s] of the prior's poles, or ``None`` without a prior."""
        if self.prior is None or self.inertia_kg_m2 is None:
            return None
        poles = np.roots(lti.denominator(self.prior, self.inertia_kg_m2))
        return float(np.min(-poles.real))

    def build(self) -> SteppedSineDesign:
        """Snap the frequencies and apply the settling rule and amplitude schedule."""
        raw = np.geomspace(self.f_min_hz, self.f_max_hz, self.n_freq)
        n_p = sorted({max(4, round(self.fs_hz / f)) for f in raw}, reverse=True)
        sigma = self.slowest_decay_rate()
        n_meas = self.n_periods - self.n_discard_min
        segs = []
        for n in n_p:
            f = self.fs_hz / n
            settle = self.n_discard_min
            if sigma is not None:
                settle = max(settle, math.ceil(self.n_decay * f / sigma - 1e-9))
            settle += math.ceil(self.delay_s * f - 1e-9)  # the response starts τ late
            amp = self.dp_amp_max_bar
            if self.prior is not None and self.target_amp_rad is not None:
                assert self.inertia_kg_m2 is not None
                gain = abs(complex(lti.frf(self.prior, self.inertia_kg_m2, 2j * np.pi * f)))
                amp = float(np.clip(self.target_amp_rad / gain, self.dp_amp_min_bar, amp))
            segs.append(SineSegment(f, n, settle, n_meas, amp))
        return SteppedSineDesign(self.fs_hz, tuple(segs))


def _check(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> None:
    ok = np.isfinite(value) or (hi == math.inf and value == math.inf)
    ok = bool(ok) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise ValueError(f"{name} must be in {left}{lo}, {hi}], got {value!r}")
