r"""Stepped-sine identification experiment (paper Sec. IV) on any backend.

At each stiffness level p̄ (m = 0) and for each axis in turn, one sinusoid at a time is applied in
the Delta Representation, the other Δp being zero:

.. math::

    \Delta p_i(t_k) = A_f \sin(2\pi f t_k), \quad t_k = k / f_s, \qquad
    (p_A, p_B, p_C) = \xi(\bar p, \Delta p_\alpha, \Delta p_\beta),

held by the runner's zero-order hold at the outer rate :math:`f_s` (50 Hz). Each segment is
preceded by ``gap_s`` of rest at Δp = 0, and each p̄ level by a reset and ``settle_s`` of rest.
The frequencies, settling periods and amplitudes come from
:class:`softarm.sysid.design.SteppedSineSpec`:

* with a prior model of the axis (the fit of the previous p̄ level, or an identified model for the
  hold-out), the settling rule :math:`n_{settle} = \max(n_{discard}, \lceil n_{decay} f /
  \sigma_{min}\rceil)` and the schedule :math:`A_f = \theta_{target}/|G_{prior}(i 2\pi f)|`;
* without one (the first level), frequencies are stepped upwards and each amplitude follows the
  gain just measured at the previous frequency,
  :math:`A_{f_j} = \theta_{target} / (g\,|\hat G(f_{j-1})|)`, with ``gain_growth`` g the rise of
  the gain allowed between adjacent frequencies (the first amplitude is ``dp_amp_start_bar``).
  With ``pilot_pass`` (default) this gain-following pass is only a pilot: its fit becomes the
  prior and the level is measured again with the scheduled amplitudes, so that every level is
  measured at the same angle amplitude. The arm is not linear: on the twin the fitted k at
  1.0 bar moved by 10 % between 2° and 4° amplitude, enough to bend k(p̄) when one level differs.

The settling grows with the arm's transport delay τ: every sine discards
:math:`\lceil \tau_{prior} f \rceil` more periods (the response starts τ late), with
:math:`\tau_{prior}` the stated ``transport_delay_s``; else a prior (an identified model's
:math:`\tau + 2\sigma_\tau` for the hold-out); else, while τ is unknown, the running estimate
:math:`\hat\tau + 2\sigma_\tau` (:func:`delay_prior`) from the points measured so far
(0 until the first axis of the first level has been measured: its pilot pass is the only part
designed without any knowledge of τ). The prior fits (pilot pass, previous level) are made
after removing :math:`e^{-i\omega\tau}` with the stated τ or the running :math:`\hat\tau`
(:func:`prior_fit`).

Every amplitude is clipped to ``[dp_amp_min_bar, dp_amp_max_bar]`` and to the pressure limit:
ξ is positively homogeneous, so :math:`\max_i p_i = \bar p + A\,c_{axis}` with
:math:`c_{axis} = \max_\pm \max_i \xi_i(0, \pm e_{axis})` (:math:`2/\sqrt3` for α, 1 for β), and
:math:`A \le (p_{max} - \text{margin} - \bar p) / c_{axis}`. A measured angle beyond
``angle_limit_deg - angle_margin_deg`` aborts the experiment (the runner vents).

The recorded :class:`~softarm.sysid.csvdata.Segment` holds only what the stack measures: the
applied Δp and the measured angles (NaN where a motion-capture frame dropped out) on the outer
time base. Gravity sags β (a DC offset), which the estimators ignore.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.allocation import PAPER_GEOMETRY, BellowsGeometry, amplitude_limit, xi
from softarm.backends.base import Backend, Command, Measurement
from softarm.config import Arm, Identification, Safety
from softarm.model.params import AXES, Axis, AxisParams, inertia
from softarm.runner import RunLog, run
from softarm.sysid.csvdata import Segment
from softarm.sysid.delay import estimate_transport_delay
from softarm.sysid.design import SineSegment, SteppedSineDesign, SteppedSineSpec
from softarm.sysid.estimator import FrequencyPoint
from softarm.sysid.pipeline import estimate_segment, fit_with_model_error

Advance = Callable[[int], None]
DELAY_PRIOR_GROUPS = 4
"""Point lists (axis × level, newest first) the running τ prior is estimated from."""


class ExperimentAbortedError(RuntimeError):
    """The experiment stopped itself (angle beyond the protective limit)."""


def pbar_levels(ident: Identification, arm: Arm) -> tuple[float, ...]:
    """The p̄ levels [bar]: the configured list, else ``n_levels`` evenly across the range."""
    if ident.pbar_levels_bar is not None:
        levels = tuple(sorted(float(p) for p in ident.pbar_levels_bar))
    else:
        lo, hi = arm.pbar_range_bar
        levels = tuple(float(p) for p in np.linspace(lo, hi, ident.n_levels))
    lo, hi = arm.pbar_range_bar
    bad = [p for p in levels if not lo <= p <= hi]
    if bad:
        raise ValueError(
            f"experiments.identification.pbar_levels_bar: {bad[0]} outside arm.pbar_range_bar "
            f"[{lo}, {hi}] bar"
        )
    return levels


def amplitude_limit_bar(
    axis: Axis,
    pbar_bar: float,
    max_pressure_bar: float,
    geometry: BellowsGeometry = PAPER_GEOMETRY,
) -> float:
    """Largest Δp amplitude [bar] on ``axis`` keeping every bellows at or below the limit."""
    e = (1.0, 0.0) if axis == "alpha" else (0.0, 1.0)
    return amplitude_limit(pbar_bar, e, max_pressure_bar, geometry)


@dataclass
class SinePolicy:
    """Runner policy: ``gap_steps`` of rest, then ``A sin(2π f k / f_s)`` on one axis."""

    pbar_bar: float
    axis: Axis
    seg: SineSegment
    fs_hz: float
    gap_steps: int
    angle_limit_rad: float
    geometry: BellowsGeometry = PAPER_GEOMETRY

    def dp(self, step: int) -> float:
        """Δp [bar] of the excited axis at outer step ``step``."""
        k = step - self.gap_steps
        if k < 0:
            return 0.0
        return self.seg.amplitude_bar * math.sin(2 * math.pi * self.seg.freq_hz * k / self.fs_hz)

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        """Setpoints ξ(p̄, Δp_α, Δp_β) with the other axis at zero."""
        if meas.valid and max(abs(meas.alpha_rad), abs(meas.beta_rad)) > self.angle_limit_rad:
            raise ExperimentAbortedError(
                f"measured angle beyond {math.degrees(self.angle_limit_rad):.1f} deg at "
                f"p̄={self.pbar_bar} bar, {self.seg.freq_hz:.3g} Hz on {self.axis}; lower "
                "experiments.identification.target_amp_deg or dp_amp_max_bar"
            )
        d = self.dp(step)
        dpa, dpb = (d, 0.0) if self.axis == "alpha" else (0.0, d)
        p = np.array(xi(self.pbar_bar, dpa, dpb, self.geometry), dtype=float).reshape(3)
        return Command(p), {"dp_alpha_bar": dpa, "dp_beta_bar": dpb, "pbar_bar": self.pbar_bar,
                            "freq_hz": self.seg.freq_hz}  # fmt: skip


class _Tap:
    """Backend proxy keeping the last measurement (to continue without a reset) and frame ages."""

    def __init__(self, backend: Backend) -> None:
        self.backend = backend
        self.clock = backend.clock
        self.last: Measurement | None = None
        self.ages: list[float] = []

    def _keep(self, m: Measurement) -> Measurement:
        self.last = m
        if m.valid:
            self.ages.append(m.time_s - m.capture_time_s)
        return m

    def reset(self, setpoints_bar: NDArray[np.float64], settle_s: float = 2.0) -> Measurement:
        return self._keep(self.backend.reset(setpoints_bar, settle_s))

    def step(self, command: Command) -> Measurement:
        return self._keep(self.backend.step(command))

    def close(self) -> None:
        self.backend.close()


@dataclass
class Recording:
    """What an experiment recorded.

    Attributes
    ----------
    segments : list of Segment
        The excitation parts (gaps left out), on one time base [s].
    pilot_segments : list of Segment
        The pilot pass of the first level (amplitude schedule only; not identified from).
    points : dict
        ``points[axis][pbar]``: quick frequency-point estimates made during the experiment.
    logs : list of RunLog
        One runner log per segment (gap included), time shifted to the common base.
    simulated_s : float
        Experiment duration on the arm [s] (rests, settling and excitation).
    frame_ages_s : list of float
        Age of each valid measurement's frame at its sampling instant [s] (backend-reported).
    """

    segments: list[Segment] = field(default_factory=list)
    pilot_segments: list[Segment] = field(default_factory=list)
    points: dict[Axis, dict[float, list[FrequencyPoint]]] = field(
        default_factory=lambda: {ax: {} for ax in AXES}
    )
    logs: list[RunLog] = field(default_factory=list)
    simulated_s: float = 0.0
    frame_ages_s: list[float] = field(default_factory=list)

    def combined_log(self) -> RunLog:
        """All runner logs concatenated on the common time base."""
        out = RunLog(time_s=np.concatenate([lg.time_s for lg in self.logs]))
        for name in ("measured", "command", "info", "truth"):
            keys = getattr(self.logs[0], name).keys()
            setattr(out, name, {k: np.concatenate([getattr(lg, name)[k] for lg in self.logs])
                                for k in keys})  # fmt: skip
        return out


def design_for(
    ident: Identification,
    fs_hz: float,
    amp_max_bar: float,
    prior: AxisParams | None,
    jj: float,
    delay_prior_s: float = 0.0,
) -> SteppedSineDesign:
    """Stepped-sine design of one axis at one level (prior: settling rule and amplitudes).

    The settling of each sine grows by ⌈τ f⌉ periods with τ the stated
    ``ident.transport_delay_s`` or, when it is None, ``delay_prior_s`` [s] (module docstring).
    """
    if ident.f_max_hz > fs_hz / 4:
        raise ValueError(
            f"experiments.identification.f_max_hz={ident.f_max_hz} must be <= outer rate / 4 = "
            f"{fs_hz / 4:g} Hz (at least 4 samples per period)"
        )
    amp_max = min(ident.dp_amp_max_bar, amp_max_bar)
    if amp_max < ident.dp_amp_min_bar:
        raise ValueError(
            f"pressure limit leaves a Δp amplitude of {amp_max:.3g} bar, below "
            f"experiments.identification.dp_amp_min_bar={ident.dp_amp_min_bar}"
        )
    return SteppedSineSpec(
        fs_hz=fs_hz, f_min_hz=ident.f_min_hz, f_max_hz=ident.f_max_hz, n_freq=ident.n_freq,
        n_periods=ident.n_periods, n_discard_min=ident.n_discard_min, n_decay=ident.n_decay,
        dp_amp_min_bar=ident.dp_amp_min_bar, dp_amp_max_bar=amp_max, prior=prior,
        inertia_kg_m2=jj if prior is not None else None,
        target_amp_rad=math.radians(ident.target_amp_deg) if prior is not None else None,
        delay_s=delay_prior_s if ident.transport_delay_s is None else ident.transport_delay_s,
    ).build()  # fmt: skip


def delay_prior(
    groups: Sequence[Sequence[FrequencyPoint]], jj: float, fs_hz: float
) -> tuple[float, float]:
    """Running estimate of the transport delay from the points measured so far: (τ̂, τ̂ + 2σ_τ)
    [s], the first to compensate the prior fits, the second for the settling rule.

    τ̂ and σ_τ come from :func:`softarm.sysid.delay.estimate_transport_delay` over the last
    :data:`DELAY_PRIOR_GROUPS` point lists (each one axis at one level; the delay is common to
    all). (0, 0) when the estimate is not supported by the data (reported as 0), below half an
    outer period 0.5/``fs_hz`` (it stays in the lag T, as in the identification), or at the top
    of the search range (no minimum inside it); the prior is at most that range.
    """
    recent = [list(g) for g in groups if len(g) >= 4][-DELAY_PRIOR_GROUPS:]
    freqs = sorted({p.freq_hz for g in recent for p in g})
    if len(freqs) < 4:
        return 0.0, 0.0
    tau_max = min(5.0, 0.75 / freqs[0])
    pts: dict[Axis, dict[float, list[FrequencyPoint]]] = {"alpha": {}}
    for i, g in enumerate(recent):
        pts["alpha"][float(i)] = g
    try:
        est = estimate_transport_delay(pts, jj, max_delay_s=tau_max)
    except (ValueError, np.linalg.LinAlgError):
        return 0.0, 0.0
    if est.delay_s < 0.5 / fs_hz or est.estimate_s > 0.95 * tau_max:
        return 0.0, 0.0
    return est.delay_s, float(min(est.delay_s + 2.0 * est.std_s, tau_max))


def prior_fit(pts: Sequence[FrequencyPoint], jj: float, delay_s: float) -> AxisParams | None:
    """The rational model of ``pts`` after removing the delay e^{-iωτ} (None below 4 points).

    Without the compensation a delay of a few tenths of a second is fitted as nearly undamped
    poles, and the settling rule then asks for millions of periods.
    """
    if len(pts) < 4:
        return None
    comp = [replace(p, G=complex(p.G * np.exp(2j * np.pi * p.freq_hz * delay_s))) for p in pts]
    return fit_with_model_error(comp, jj)[0].params


def estimate_kwargs(ident: Identification, fs_hz: float) -> dict[str, Any]:
    """Estimator options shared by the experiment, the pipeline and the hold-out."""
    return {
        "min_discard_periods": ident.n_discard_min,
        "zoh_rate_hz": fs_hz if ident.zoh_correction else None,
        "delay_s": ident.delay_s,
        "max_measure_periods": ident.measure_periods,
    }


def planned_steps(
    ident: Identification, fs_hz: float, n_levels: int, *, pilot: bool | None = None
) -> int:
    """Outer steps of an experiment without priors (for the progress bar).

    ``pilot``: count the first level's pilot pass (default: ``ident.pilot_pass``).
    """
    d = design_for(ident, fs_hz, math.inf, None, 1.0)
    per_axis = sum(s.n_samples for s in d.segments) + len(d.segments) * round(ident.gap_s * fs_hz)
    extra = int(ident.pilot_pass if pilot is None else pilot)
    return 2 * (n_levels + extra) * per_axis


def run_stepped_sine(
    backend: Backend,
    ident: Identification,
    arm: Arm,
    safety: Safety,
    levels: Sequence[float],
    *,
    priors: Callable[[Axis, float], AxisParams | None] | None = None,
    prior_delay_s: float | None = None,
    observer: Callable[[], dict[str, float]] | None = None,
    advance: Advance | None = None,
    t0_s: float = 0.0,
) -> Recording:
    """Run the experiment at each p̄ of ``levels`` (both axes) and return the recording.

    Parameters
    ----------
    backend : Backend
        Any backend (twin, fake, hardware) driven through :func:`softarm.runner.run`.
    ident, arm, safety : config sections
        Design and estimator options; M, R0 for J = M R0²/4; the pressure and angle limits.
    levels : sequence of float
        p̄ levels [bar], run in the given order.
    priors : callable, optional
        ``priors(axis, pbar)`` → prior model (e.g. an identified LPV model for a hold-out). Without
        it the first level uses the fit of a gain-following pilot pass (``ident.pilot_pass``; else
        the gain-following amplitudes themselves) and each later level the fit of the level
        before.
    prior_delay_s : float, optional
        Prior transport delay [s] for the settling (e.g. τ + 2σ_τ of the identified model for
        a hold-out). Ignored when ``ident.transport_delay_s`` is stated; without either, the
        running estimate :func:`delay_prior` of the points measured so far is used.
    observer : callable, optional
        Ground-truth observer logged by the runner (simulation only).
    advance : callable, optional
        Progress callback, called with the number of outer steps done.
    t0_s : float
        Start of the common time base [s].
    """
    fs = backend.clock.outer_rate_hz
    exp = _Experiment(
        _Tap(backend), ident, safety, observer, advance, fs,
        jj=inertia(0.0, arm.link_mass_kg, arm.radius_m), gap=round(ident.gap_s * fs),
        angle_limit_rad=math.radians(safety.angle_limit_deg - safety.angle_margin_deg),
        est_kw=estimate_kwargs(ident, fs), t_s=t0_s,
        geometry=BellowsGeometry(arm.bellows_angles_deg),
    )  # fmt: skip
    last_fit: dict[Axis, AxisParams | None] = {ax: None for ax in AXES}
    stated = ident.transport_delay_s
    learn_delay = stated is None and prior_delay_s is None
    exp.delay_prior_s = exp.delay_hat_s = stated if stated is not None else (prior_delay_s or 0.0)
    for pb in levels:
        exp.first = True  # a reset (and settle_s of rest) at each level
        exp.t_s += ident.settle_s
        exp.rec.simulated_s += ident.settle_s
        for ax in AXES:
            prior = priors(ax, pb) if priors is not None else last_fit[ax]
            if prior is None and ident.pilot_pass:
                pilot = exp.measure(pb, ax, None, keep=False)
                exp.learn_delay(pilot, learn_delay)
                prior = prior_fit(pilot, exp.jj, exp.delay_hat_s)
            pts = exp.measure(pb, ax, prior, keep=True)
            exp.learn_delay(pts, learn_delay)
            exp.rec.points[ax][pb] = pts
            if len(pts) >= 4:
                last_fit[ax] = prior_fit(pts, exp.jj, exp.delay_hat_s)
    exp.rec.frame_ages_s = exp.tap.ages
    return exp.rec


@dataclass
class _Experiment:
    """The running experiment: the backend tap, its options, the recording and the time base."""

    tap: _Tap
    ident: Identification
    safety: Safety
    observer: Callable[[], dict[str, float]] | None
    advance: Advance | None
    fs: float
    jj: float
    gap: int
    angle_limit_rad: float
    est_kw: dict[str, Any]
    t_s: float
    geometry: BellowsGeometry = PAPER_GEOMETRY
    first: bool = True  # the next segment starts with a reset
    rec: Recording = field(default_factory=Recording)
    delay_prior_s: float = 0.0  # τ the settling allows for [s] (module docstring)
    delay_hat_s: float = 0.0  # τ removed before the prior fits [s]
    measured: list[list[FrequencyPoint]] = field(default_factory=list)

    def learn_delay(self, pts: list[FrequencyPoint], update: bool) -> None:
        """Keep ``pts`` and, with ``update``, re-estimate the settling's τ prior from them."""
        self.measured.append(pts)
        if update:
            self.delay_hat_s, self.delay_prior_s = delay_prior(self.measured, self.jj, self.fs)

    def measure(
        self, pb: float, ax: Axis, prior: AxisParams | None, keep: bool
    ) -> list[FrequencyPoint]:
        """One axis at one level: every frequency of the design (``keep``: record segments)."""
        ident = self.ident
        p0 = np.array(xi(pb, 0.0, 0.0, self.geometry), dtype=float).reshape(3)
        a_lim = amplitude_limit_bar(
            ax, pb, self.safety.max_pressure_bar - ident.pressure_margin_bar, self.geometry
        )
        design = design_for(ident, self.fs, a_lim, prior, self.jj, self.delay_prior_s)
        pts: list[FrequencyPoint] = []
        for seg in design.segments:
            if prior is None:
                amp = _follow_gain(ident, pts[-1].G if pts else None)
                hi = min(ident.dp_amp_max_bar, a_lim)
                seg = replace(seg, amplitude_bar=float(np.clip(amp, ident.dp_amp_min_bar, hi)))
            s = self._run_segment(pb, ax, seg, p0)
            (self.rec.segments if keep else self.rec.pilot_segments).append(s)
            pts.append(estimate_segment(s, ax, **self.est_kw))
            if self.advance is not None:
                self.advance(self.gap + seg.n_samples)
        return pts

    def _run_segment(
        self, pb: float, ax: Axis, seg: SineSegment, p0: NDArray[np.float64]
    ) -> Segment:
        """Run one sine (after its gap) and return its excitation part on the common time base."""
        gap, fs, tap = self.gap, self.fs, self.tap
        pol = SinePolicy(pb, ax, seg, fs, gap, self.angle_limit_rad, self.geometry)
        reset = None if self.first else (lambda: _last(tap))
        log = run(tap, pol, gap + seg.n_samples, p0, settle_s=self.ident.settle_s,
                  observer=self.observer, reset=reset)  # fmt: skip
        self.first = False
        log.time_s = log.time_s + self.t_s
        self.t_s += (gap + seg.n_samples) / fs
        self.rec.simulated_s += (gap + seg.n_samples) / fs
        self.rec.logs.append(log)
        sl = slice(gap, None)
        return Segment(pb, seg.freq_hz, ax, log.time_s[sl].copy(),
                       log.info["dp_alpha_bar"][sl].copy(), log.info["dp_beta_bar"][sl].copy(),
                       log.measured["alpha_rad"][sl].copy(),
                       log.measured["beta_rad"][sl].copy())  # fmt: skip


def _follow_gain(ident: Identification, g_prev: complex | None) -> float:
    """Amplitude [bar] from the gain at the previous frequency (module docstring)."""
    if g_prev is None:
        return ident.dp_amp_start_bar
    gain = abs(g_prev)
    if not (math.isfinite(gain) and gain > 0):
        return ident.dp_amp_start_bar
    return math.radians(ident.target_amp_deg) / (ident.gain_growth * gain)


def _last(tap: _Tap) -> Measurement:
    assert tap.last is not None
    return tap.last
