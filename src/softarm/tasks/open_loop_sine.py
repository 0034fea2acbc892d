"""Open-loop stepped sine on a backend, recorded as :class:`~softarm.sysid.csvdata.Segment` s.

A small, self-contained recorder used by ``softarm track`` to identify a model when none is
given (until the identification command's own experiment is used). Per p̄ level and axis, the
segments of a :class:`~softarm.sysid.design.SteppedSineDesign` at the outer rate are played back
to back in one run: :math:`\\Delta p_i(t) = A \\sin(2\\pi f t)` [bar] on the excited axis, 0 on
the other, mapped by ξ at fixed p̄ and held over each 20 ms period. Sample n pairs the input
u_n applied over [t_n, t_n+1) with the angle measured at t_n (the runner's row n), so the
estimate is G(iω) times the hold (pass ``zoh_rate_hz`` = outer rate to the estimator) times the
motion-capture latency (pass ``delay_s``). Invalid frames are filled by linear interpolation
(they are rare and isolated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softarm.allocation import xi
from softarm.backends.base import Backend, Command, Measurement
from softarm.model.params import AXES, Axis
from softarm.runner import run
from softarm.sysid.csvdata import Segment
from softarm.sysid.design import SteppedSineDesign, SteppedSineSpec

Array = NDArray[np.float64]


@dataclass
class _Player:
    pbar_bar: float
    axis: Axis
    dp_bar: Array

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        u = float(self.dp_bar[min(step, self.dp_bar.size - 1)])
        dpa, dpb = (u, 0.0) if self.axis == "alpha" else (0.0, u)
        return Command(np.array(xi(self.pbar_bar, dpa, dpb), dtype=float).reshape(3)), {"u": u}


def fill_invalid(y: Array, valid: Array) -> Array:
    """Linear interpolation over invalid samples (NaN or ``valid`` false)."""
    ok = (valid > 0.5) & np.isfinite(y)
    if ok.all():
        return y.copy()
    if not ok.any():
        raise ValueError("no valid sample to interpolate from")
    idx = np.arange(y.size)
    return np.interp(idx, idx[ok], y[ok])


def default_design(fs_hz: float, amplitude_bar: float = 0.1) -> SteppedSineDesign:
    """0.3–12 Hz, 16 frequencies, 10 periods (4 discarded) at a constant Δp amplitude [bar]."""
    spec = SteppedSineSpec(
        fs_hz=fs_hz,
        f_min_hz=0.3,
        f_max_hz=min(12.0, fs_hz / 4),
        n_freq=16,
        dp_amp_min_bar=amplitude_bar,
        dp_amp_max_bar=amplitude_bar,
    )
    return spec.build()


def record_stepped_sine(
    backend: Backend,
    pbar_levels_bar: tuple[float, ...] = (1.0, 1.1, 1.2),
    design: SteppedSineDesign | None = None,
    settle_s: float = 2.0,
) -> list[Segment]:
    """Record one segment per (p̄, axis, frequency) (timing in the module docstring)."""
    fs = backend.clock.outer_rate_hz
    des = design if design is not None else default_design(fs)
    if abs(des.fs_hz - fs) > 1e-9:
        raise ValueError(f"design rate {des.fs_hz} Hz differs from the outer rate {fs} Hz")
    segments = []
    for pbar in pbar_levels_bar:
        for axis in AXES:
            inputs = [des.segment_input(i)[1] for i in range(len(des.segments))]
            u = np.concatenate(inputs)
            p0 = np.array(xi(pbar, 0.0, 0.0), dtype=float).reshape(3)
            log = run(backend, _Player(pbar, axis, u), u.size, p0, settle_s=settle_s)
            y_all = fill_invalid(log.measured[f"{axis}_rad"], log.measured["valid"])
            other = "beta" if axis == "alpha" else "alpha"
            y_other = fill_invalid(log.measured[f"{other}_rad"], log.measured["valid"])
            start = 0
            for seg, u_seg in zip(des.segments, inputs, strict=True):
                sl = slice(start, start + u_seg.size)
                start += u_seg.size
                t = np.arange(u_seg.size) / fs
                zero = np.zeros_like(u_seg)
                ya, yb = (y_all[sl], y_other[sl]) if axis == "alpha" else (y_other[sl], y_all[sl])
                segments.append(
                    Segment(
                        pbar_bar=pbar,
                        freq_hz=seg.freq_hz,
                        excited=axis,
                        t_s=t,
                        dp_alpha_bar=u_seg if axis == "alpha" else zero,
                        dp_beta_bar=zero if axis == "alpha" else u_seg,
                        alpha_rad=ya,
                        beta_rad=yb,
                    )
                )
    return segments


def duration_s(design: SteppedSineDesign, n_levels: int) -> float:
    """Simulated time of :func:`record_stepped_sine` without the settling [s]."""
    return math.fsum(s.duration_s(design.fs_hz) for s in design.segments) * 2 * n_levels
