r"""Model-based prediction of the angle over a missing or rejected motion-capture frame.

At outer step k the controller needs the angle :math:`y_k`. When the frame is missing (or the
supervisor rejected it, :mod:`softarm.supervisor`) the tracking policy feeds the controller
:math:`\hat y_k`, the last valid measurement propagated by the identified model's response to
the inputs applied since, instead of the stale angle (whose error step, about the distance the
arm moves per sample, kicks the loop).

Model
-----
Per axis, the identified LPV model at the scheduled stiffness :math:`\bar p_k` (clipped to the
identified range) and load :math:`m_k` (:mod:`softarm.model.lpv`, paper eq. (13)),

.. math::

    G(s) = \frac{\eta}{T s + 1}\,\frac{1}{J s^2 + d s + k}\,e^{-s (\tau + \tau_m)},

is discretised exactly at the outer period :math:`dt` with a zero-order hold and the delay
:math:`\tau + \tau_m` (the model's transport delay plus the motion-capture latency
``feedback.measurement_delay_s``: whole samples, and the fraction by the modified z-transform,
:func:`softarm.control.closed_loop.plant_with_delay`), the same discrete model delay
compensation and the learning's nominal loop use. Its transfer function
:math:`y = \frac{B(z^{-1})}{A(z^{-1})} u` (order n, strictly proper) gives the input–output
recursion; the predictor uses it *differenced*,

.. math::

    A(z^{-1})(1 - z^{-1})\,\hat y_k = B(z^{-1})(1 - z^{-1})\,u_k,

i.e. :math:`\hat y_k = -\sum_{i=1}^{n+1} \bar a_i y_{k-i} + \sum_{i=1}^{n+1} \bar b_i u_{k-i}`,
so a constant offset between the model and the arm (static model error, the integrator's
share, an unmodelled constant torque) cancels and only the model's *change* over the gap
enters. The state of the recursion is the last n + 1 fed angles (measured, or predicted within
a gap) and inputs, so no observer gain is tuned: it is the deadbeat observer of the model.

The input is the controller's linear share :math:`u_k = \Delta p_k - \Delta p_{ff,k}` [bar]
(its output minus the gravity feedforward, which cancels gravity at the set point, so that the
linear model holds). A prediction needs a full history (n + 1 steps after the start) and coasts
for at most ``max_coast`` consecutive invalid frames (the supervisor's hold time,
``SupervisorConfig.hold_time_s`` / dt: a longer gap stops the arm anyway); otherwise the predictor
returns None and the caller holds the last valid angle. Noise: with white measurement noise σ
the prediction's noise is :math:`\sigma \|\bar a\|_2` (about 3–4 σ for the identified twin),
far below the stale angle's error during a move.

Rates: :meth:`FramePredictor.record` runs every outer step (50 Hz, a few list operations); the
model is discretised only on an invalid frame.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from softarm.control.closed_loop import plant_with_delay
from softarm.control.feedback import FeedbackConfig, LPVModelLike, Pair, clip_pbar
from softarm.control.tuning import transport_delay_s
from softarm.model.params import AXES, Axis

Array = NDArray[np.float64]


def prediction_coefficients(
    model: LPVModelLike, fb: FeedbackConfig, axis: Axis, pbar_bar: float, mass_kg: float
) -> tuple[Array, Array]:
    r"""Coefficients :math:`(\bar a_1..\bar a_{n+1}, \bar b_1..\bar b_{n+1})` of the differenced
    recursion (module docstring) of ``axis`` at p̄ [bar] (clipped) and load ``mass_kg`` [kg].

    :math:`\hat y_k = -\bar a \cdot (y_{k-1}, .., y_{k-n-1}) + \bar b \cdot (u_{k-1}, ..,
    u_{k-n-1})` [rad], u in bar.
    """
    dt = fb.dt_s
    delay = transport_delay_s(model) + fb.measurement_delay_s
    whole = math.floor(delay / dt + 1e-9)
    frac = max(delay - whole * dt, 0.0)
    frac = 0.0 if frac < 1e-9 * dt else frac
    A, B, C = plant_with_delay(model, axis, clip_pbar(model, pbar_bar), mass_kg, dt, whole, frac)
    num, den = scipy.signal.ss2tf(A, B, C, np.zeros((1, 1)))
    num_d = np.convolve(np.asarray(num[0], float), [1.0, -1.0])
    den_d = np.convolve(np.asarray(den, float), [1.0, -1.0])
    return den_d[1:] / den_d[0], num_d[1:] / den_d[0]


class FramePredictor:
    """Predicts both angles over invalid frames (module docstring).

    Parameters
    ----------
    model : LPVModelLike
        Identified LPV model.
    feedback : FeedbackConfig
        Controller configuration (period ``dt_s``, ``measurement_delay_s``).
    max_coast : int
        Most consecutive invalid frames predicted, ≥ 0 (0: always hold the stale angle).
    """

    def __init__(self, model: LPVModelLike, feedback: FeedbackConfig, max_coast: int) -> None:
        if max_coast < 0:
            raise ValueError(f"max_coast must be >= 0, got {max_coast!r}")
        self.model = model
        self.feedback = feedback
        self.max_coast = max_coast
        n = len(prediction_coefficients(model, feedback, "alpha", model.pbar_range_bar[0], 0)[0])
        self.n = n
        self._y: dict[str, deque[float]] = {a: deque(maxlen=n) for a in AXES}
        self._u: dict[str, deque[float]] = {a: deque(maxlen=n) for a in AXES}
        self.coast = 0

    def angle(self, meas: Pair | None, pbar_bar: float, mass_kg: float) -> Pair | None:
        """The angle (α, β) [rad] to feed at this step: ``meas`` when valid (None: invalid),
        else the prediction at (p̄, m), or None when the history is short or the gap too long.
        The result (or, when None, nothing) enters the history: call once per step, before
        :meth:`record`."""
        if meas is not None:
            self.coast = 0
            for a, v in zip(AXES, meas, strict=True):
                self._y[a].appendleft(float(v))
            return meas
        self.coast += 1
        full = all(len(self._y[a]) == self.n and len(self._u[a]) == self.n for a in AXES)
        if not full or self.coast > self.max_coast:
            for a in AXES:  # the recursion's history is broken: start it afresh
                self._y[a].clear()
                self._u[a].clear()
            return None
        out = []
        for a in AXES:
            abar, bbar = prediction_coefficients(self.model, self.feedback, a, pbar_bar, mass_kg)
            y = -float(abar @ np.asarray(self._y[a])) + float(bbar @ np.asarray(self._u[a]))
            self._y[a].appendleft(y)
            out.append(y)
        return out[0], out[1]

    def record(self, u_bar: Pair) -> None:
        """The linear input :math:`u_k = \\Delta p_k - \\Delta p_{ff,k}` [bar] of this step."""
        for a, v in zip(AXES, u_bar, strict=True):
            self._u[a].appendleft(float(v))
