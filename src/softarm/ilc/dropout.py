r"""Lost-frame guard: no learning signal where a lost frame's predicted kick matters.

A lost motion-capture frame is a masked run of the lifted output window
:math:`\hat y = [y_1, \dots, y_N]` that starts after its first sample (a masked *start* is the
pre-roll of a task, not a lost frame). While a frame is lost the tracking policy feeds the
controller an angle :math:`f_i` (:mod:`softarm.tasks.tracking`): the identified model's
prediction from the last valid one (:mod:`softarm.control.predictor`), or the last valid angle
:math:`y_{a-1}` itself where it cannot predict (the default here when the fed angles are not
given), so the loop acts on a measurement error

.. math::

    w_i = f_i - \tilde y_i, \qquad
    \tilde y_i = y_{a-1} + \frac{i - (a - 1)}{b + 1 - (a - 1)}\,(y_{b+1} - y_{a-1}),
    \qquad a \le i \le b,

for a run :math:`a..b` of output indices, :math:`\tilde y_i` being what the valid neighbours
:math:`y_{a-1}, y_{b+1}` say the true angle was (linear interpolation) [rad]. The controller
acts on :math:`e = r - y_{meas}`, so a measurement error enters the closed loop exactly as a
reference offset of :math:`-w`: output index :math:`i` is the frame of step :math:`i + 1`, so it
enters the lifted input window at :math:`\delta_{i+1} = -w_i`. The predicted *kick* (the loop's
reaction to it) is

.. math::

    \hat k = P\,\delta, \qquad P_{ij} = h_{i-j}\ (i \ge j),

with :math:`h` the Markov parameters of the learning's nominal closed loop (identified model and
feedback, with its delay samples; :func:`softarm.ilc.lifted.markov_parameters`). A loop whose true
delay may be up to :math:`s` samples longer (the certificate's delay set) is covered by the
envelope :math:`\kappa_i = \max_{0 \le d \le s} |\hat k_{i-d}|`.

A lost frame *matters* when the peak of its predicted kick exceeds the level of error the trial
has anyway, :func:`error_level`: the robust spread :math:`\theta = 1.4826\,\mathrm{median}_i
|e_i|` of the trial's own unmasked error [rad] (near convergence, the non-repetitive floor). The
samples of a lost frame that matters from the first to the last where its envelope exceeds 1 %
of its peak, :math:`\kappa_i > 0.01 \max_j \kappa_j` (its predicted support, ringing included),
carry no learning signal (:func:`kick_guard`); a lost
frame whose predicted kick stays below θ masks nothing. Rationale: the norm-optimal update
copies an error feature into the next correction about one to one, so a kick below the error the
learning has left does not change the order of the next trial's error, and masking it would
only remove learning signal; a kick above it would be learnt as if it repeated. The *span* of a
kick that matters is its whole predicted support, not only where the prediction exceeds θ,
because the linear nominal model underestimates the loaded arm's reaction: on the hanging twin
the measured response to a one-sample reference pulse during the carry was 2–4 × the nominal
one (one sample later, ringing for 0.4 s; amplitude- and sign-dependent, i.e. nonlinear), so
the kick that stalled the learning measured 3° where the model predicts 0.7°. The amplitude
decides *whether* a lost frame is masked: on a slow loop (low crossover) :math:`|h|` is small, so
a lost frame predicts a small kick and usually masks nothing; on a fast loop the kick is large
and its span (about the loop's settling time) is masked; a lost frame during a still phase
(:math:`w \approx 0`) masks nothing. Masking is preferred to subtracting :math:`\hat k` from the
error for the same reason: a subtracted prediction error would be learnt, while a masked sample
only misses one update.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softarm.ilc.lifted import toeplitz_matvec

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
MAD_TO_STD = 1.4826  # σ of a normal sample = 1.4826 × its median absolute deviation
REL_TOL = 0.01  # a kick that matters is masked until it is below 1 % of its peak


def lost_frame_inputs(
    y: npt.ArrayLike, ok: npt.ArrayLike, fed: npt.ArrayLike | None = None
) -> list[FloatArray]:
    r"""Reference-equivalent input :math:`\delta` [rad] of each lost frame (masked run) in ``y``.

    ``y`` is the lifted output window [rad] and ``ok`` its mask (True: a valid sample); ``fed``
    the angle the controller was fed on each sample [rad] (only the masked ones are read; None:
    the last valid angle, the stale hold); see the module docstring for
    :math:`\delta_{i+1} = -w_i`. Runs at the start (no valid sample before) or at the end (none
    after: their reaction lies beyond the horizon) inject nothing and are not listed.
    """
    y = np.asarray(y, dtype=float)
    f = None if fed is None else np.asarray(fed, dtype=float)
    bad = ~np.asarray(ok, dtype=bool)
    n = y.size
    edges = np.diff(np.r_[0, bad.astype(np.int8), 0])
    out: list[FloatArray] = []
    for a, stop in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True):
        if a == 0 or stop >= n:
            continue
        b = stop - 1  # masked run a..b, valid neighbours a - 1 and b + 1
        before, after = y[a - 1], y[b + 1]
        idx = np.arange(a, b + 1)
        w = -(idx - (a - 1)) / (b + 2 - a) * (after - before)  # held minus interpolated
        if f is not None:
            w = w + np.nan_to_num(f[idx] - before)  # fed (a prediction) minus interpolated
        delta = np.zeros(n)
        inside = idx + 1 < n
        delta[idx[inside] + 1] = -w[inside]
        out.append(delta)
    return out


def lost_frame_input(
    y: npt.ArrayLike, ok: npt.ArrayLike, fed: npt.ArrayLike | None = None
) -> FloatArray:
    r""":math:`\delta` [rad] of all lost frames in ``y`` (the sum of :func:`lost_frame_inputs`)."""
    deltas = lost_frame_inputs(y, ok, fed)
    return np.sum(deltas, axis=0) if deltas else np.zeros(np.asarray(y).size)


def kick_envelope(delta: npt.ArrayLike, h: npt.ArrayLike, extra_delay: int = 0) -> FloatArray:
    r"""Envelope :math:`\kappa_i = \max_{0 \le d \le s} |(P\delta)_{i-d}|` [rad], ``h`` the N
    nominal Markov parameters and :math:`s` = ``extra_delay`` samples of delay uncertainty."""
    h = np.asarray(h, dtype=float)
    delta = np.asarray(delta, dtype=float)
    if extra_delay < 0:
        raise ValueError(f"extra_delay must be >= 0, got {extra_delay!r}")
    if delta.size != h.size:
        raise ValueError(f"h has {h.size} Markov parameters, the window {delta.size} samples")
    k = np.abs(toeplitz_matvec(h, delta))
    env = k.copy()
    for d in range(1, min(extra_delay, k.size - 1) + 1):
        env[d:] = np.maximum(env[d:], k[:-d])
    return env


def predicted_kick(
    y: npt.ArrayLike,
    ok: npt.ArrayLike,
    h: npt.ArrayLike,
    extra_delay: int = 0,
    fed: npt.ArrayLike | None = None,
) -> FloatArray:
    r"""Envelope :math:`\kappa` [rad] of the loop's predicted reaction to all lost frames in
    ``y`` (:func:`lost_frame_input`, :func:`kick_envelope`)."""
    return kick_envelope(lost_frame_input(y, ok, fed), h, extra_delay)


def error_level(e: npt.ArrayLike, ok: npt.ArrayLike) -> float:
    r""":math:`\theta = 1.4826\,\mathrm{median}|e_i|` over the valid samples [rad] (0 if none):
    the robust spread of the trial's error, insensitive to a short kick."""
    v = np.asarray(e, dtype=float)[np.asarray(ok, dtype=bool)]
    return float(MAD_TO_STD * np.median(np.abs(v))) if v.size else 0.0


def kick_guard(
    ok: npt.ArrayLike,
    y: npt.ArrayLike,
    e: npt.ArrayLike,
    h: npt.ArrayLike,
    extra_delay: int = 0,
    fed: npt.ArrayLike | None = None,
) -> tuple[BoolArray, float]:
    r"""``ok`` with the span of every lost frame whose predicted kick matters also False.

    Parameters
    ----------
    ok : bool array
        Valid samples of the lifted window.
    y, e : arrays
        Measured outputs and errors :math:`y_{SP} - y` [rad] of the window (only ``ok`` is used).
    h : array
        Markov parameters of the nominal closed loop (N values).
    extra_delay : int
        Samples by which the true loop delay may exceed the nominal one.
    fed : array, optional
        The angle fed to the controller on each sample [rad] (None: the stale hold).

    Returns
    -------
    ok : bool array
        Where the error may drive learning: ``ok`` without, for each lost frame with
        :math:`\max_j \kappa_j > \theta`, the samples from the first to the last with
        :math:`\kappa_i > 0.01 \max_j \kappa_j` (κ its :func:`kick_envelope`, θ the trial's
        :func:`error_level`).
    threshold : float
        θ [rad] (0 without a lost frame).
    """
    good = np.asarray(ok, dtype=bool)
    keep = good.copy()
    deltas = lost_frame_inputs(y, good, fed)
    if not deltas:
        return keep, 0.0
    theta = error_level(e, good)
    for delta in deltas:
        env = kick_envelope(delta, h, extra_delay)
        peak = float(env.max())
        if peak > theta:
            above = np.nonzero(env > REL_TOL * peak)[0]
            keep[above[0] : above[-1] + 1] = False
    return keep, theta


@dataclass(frozen=True)
class KickModel:
    """What :func:`kick_guard` needs per axis: the nominal loop's Markov parameters.

    Attributes
    ----------
    markov : mapping axis -> array
        :math:`h_0 .. h_{N-1}` of the nominal closed loop r → y (lifted, one-sample shift).
    extra_delay : int
        Samples by which the true loop delay may exceed the nominal one.
    """

    markov: Mapping[str, FloatArray]
    extra_delay: int = 0

    def guard(
        self,
        axis: str,
        ok: npt.ArrayLike,
        y: npt.ArrayLike,
        e: npt.ArrayLike,
        fed: npt.ArrayLike | None = None,
    ) -> tuple[BoolArray, float]:
        """:func:`kick_guard` of ``axis``."""
        return kick_guard(ok, y, e, self.markov[axis], self.extra_delay, fed)
