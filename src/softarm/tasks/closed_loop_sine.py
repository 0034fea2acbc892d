"""Closed-loop stepped sine: reference sinusoids in, measured angle out, against the nominal model.

For each frequency :math:`f = f_s / N_p` (integer samples per period at the 50 Hz outer rate) the
reference of one axis is :math:`r_n = A \\sin(2\\pi f t_n)` [rad] about the origin (the other axis
held at 0), p̄ fixed at the nominal p̄ (the middle of the model's range), no load; the loop is
the tracking policy of :mod:`softarm.tasks.tracking`. The frequency response
:math:`\\hat T(e^{i\\omega dt})` from the
reference samples to the measured angle samples is estimated by
:func:`softarm.sysid.estimator.correlate` on whole periods after the settling periods. No hold
or delay correction is applied: the discrete closed-loop model maps samples to samples, and its
response is :math:`T(z) = C (zI - A)^{-1} B + D` at :math:`z = e^{i\\omega dt}`.

The comparison metric per frequency is the relative error
:math:`|T_{model} - \\hat T| / |\\hat T|`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Backend
from softarm.control.closed_loop import DiscreteClosedLoop, nominal_pbar_bar
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.control.trajectories import Trajectory
from softarm.control.tuning import transport_delay_s
from softarm.model.params import AXES, Axis
from softarm.sysid.estimator import correlate
from softarm.tasks.tracking import run_tracking

Array = NDArray[np.float64]
DEFAULT_SAMPLES_PER_PERIOD = (200, 100, 50, 25, 20, 15, 12, 10, 8, 6, 5, 4)


@dataclass(frozen=True)
class ClosedLoopFRF:
    """Measured closed-loop response of one axis: frequencies [Hz], complex T̂, its std."""

    axis: Axis
    freq_hz: Array
    T: NDArray[np.complex128]
    std: Array


def fill_invalid(y: Array, valid: Array) -> Array:
    """Linear interpolation over invalid samples (NaN or ``valid`` false)."""
    ok = (valid > 0.5) & np.isfinite(y)
    if ok.all():
        return y.copy()
    if not ok.any():
        raise ValueError("no valid sample to interpolate from")
    idx = np.arange(y.size)
    return np.interp(idx, idx[ok], y[ok])


def model_response(cl: DiscreteClosedLoop, freq_hz: Array) -> NDArray[np.complex128]:
    """T(e^{iωdt}) = C (zI − A)^{-1} B + D of a discrete closed loop at ``freq_hz`` [Hz]."""
    z = np.exp(2j * np.pi * np.asarray(freq_hz) * cl.dt_s)
    n = cl.A.shape[0]
    out = np.empty(z.size, dtype=complex)
    for i, zi in enumerate(z):
        out[i] = (cl.C @ np.linalg.solve(zi * np.eye(n) - cl.A, cl.B))[0, 0] + cl.D[0, 0]
    return out


def measure_closed_loop(
    backend: Backend,
    model: LPVModelLike,
    feedback: FeedbackConfig,
    axis: Axis,
    amplitude_rad: float = np.radians(3.0),
    samples_per_period: Sequence[int] = DEFAULT_SAMPLES_PER_PERIOD,
    n_periods: int = 8,
    n_discard: int = 3,
    pbar_bar: float | None = None,
    settle_s: float = 2.0,
    p_max_bar: float = 3.0,
) -> ClosedLoopFRF:
    """Closed-loop stepped sine on ``axis`` (one tracking run per frequency) at ``pbar_bar``
    (default the middle of the model's range); the model's transport delay τ adds
    ⌈τ f⌉ discarded periods."""
    fs = 1.0 / feedback.dt_s
    pbar_bar = nominal_pbar_bar(model) if pbar_bar is None else pbar_bar
    freqs, gains, stds = [], [], []
    for n_p in samples_per_period:
        late = math.ceil(transport_delay_s(model) * fs / n_p - 1e-9)
        n = n_p * (n_periods + late)
        k = np.arange(n)
        r = amplitude_rad * np.sin(2 * np.pi * k / n_p)
        zero = np.zeros(n)
        alpha, beta = (r, zero) if axis == "alpha" else (zero, r)
        traj = Trajectory(feedback.dt_s, alpha, beta, np.full(n, pbar_bar), zero)
        res = run_tracking(backend, model, feedback, traj, settle_s=settle_s, p_max_bar=p_max_bar)
        y = fill_invalid(res.log.measured[f"{axis}_rad"], res.log.measured["valid"])
        pt = correlate(r, y, fs, fs / n_p, n_discard_periods=n_discard + late)
        freqs.append(fs / n_p)
        gains.append(pt.G)
        stds.append(pt.std)
    return ClosedLoopFRF(axis, np.array(freqs), np.array(gains), np.array(stds))


def relative_errors(frf: ClosedLoopFRF, cl: DiscreteClosedLoop) -> Array:
    """|T_model − T̂| / |T̂| per frequency."""
    return np.asarray(np.abs(model_response(cl, frf.freq_hz) - frf.T) / np.abs(frf.T))


__all__ = ["AXES", "ClosedLoopFRF", "measure_closed_loop", "model_response", "relative_errors"]
