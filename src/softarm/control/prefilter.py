r"""Reference prefilter: the inverse of the nominal closed loop on the planned set point.

The feedback loop (:mod:`softarm.control.feedback`) cancels the mechanical poles, so from the
reference to the measured angle it is type 1 with velocity constant :math:`K_v = \kappa\eta
\approx \omega_c`: a move at angular rate :math:`\dot r` lags by :math:`\approx \dot r/\omega_c`
(19° for the 187°/s of the loaded carry at 10 rad/s). The set point of every task is planned in
advance, so a two-degree-of-freedom design can remove that lag without touching the loop: the
controller is given

.. math:: r_f = F\,SP, \qquad F(s) \approx T(s)^{-1},

and the measured angle follows :math:`T r_f \approx SP`. Stability and margins are those of the
feedback loop alone (the prefilter is outside it); the serial ILC correction is added *after*
the prefilter, so the learning's lifted map from the correction to the angle is unchanged and
only its reference input (the disturbance :math:`d = P\,r_f`) includes the prefilter
(:func:`softarm.tasks.learning.lifted_reference`).

Low-order inverse
-----------------
With :math:`T_0(z)` the realised nominal closed loop of the identified model (p̄ mid-range,
m = 0, no delay; :func:`softarm.control.closed_loop.realised_closed_loop`) and
:math:`\theta` the delay outside it (the model's transport delay τ plus the motion-capture
latency τ_m [s]), the loop gain is :math:`L = e^{-s\theta} L_0` with
:math:`1/L_0 = 1/T_0 - 1 = a_1 s + a_2 s^2 + a_3 s^3 + \dots`, so

.. math::

    \frac{1}{T(s)} = 1 + \frac{e^{s\theta}}{L_0(s)} = 1 + c_1 s + c_2 s^2 + c_3 s^3 + O(s^4),

    c_1 = a_1, \quad c_2 = a_2 + \theta a_1, \quad c_3 = a_3 + \theta a_2 + \tfrac{\theta^2}{2} a_1

(:math:`c_1 = 1/K_v` [s]). :math:`a_k` are fitted by complex least squares to
:math:`1/T_0(e^{i\omega\,dt}) - 1` on 24 frequencies in :math:`(0, 0.2\,\omega_c]`, where the
series converges fast. The prefilter is then

.. math:: r_{f,n} = SP_n + c_1 \dot{SP}_n + c_2 \ddot{SP}_n + c_3 \dddot{SP}_n,

with the derivatives of the planned set point by central differences at the outer rate (the
trajectories are minimum-jerk, so they exist and are bounded). The truncation error of the
inverse is :math:`O((\omega/\omega_c)^4)` of the set point's spectrum at ω; the rest of the
iteration-0 error is the plant's departure from the identified model (flexible mode, coupling,
valve limits) and the load's mis-scheduling, which the feedback and the learning handle as
before. Only the identified model and the controller configuration are used.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from softarm.control.closed_loop import nominal_pbar_bar, realised_closed_loop
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.control.tuning import transport_delay_s
from softarm.model.params import AXES, Axis

Array = NDArray[np.float64]
PREFILTERS = ("none", "inverse")
ORDER = 3  # derivatives of the set point the prefilter uses


def _inverse_coefficients_zero_delay(model: LPVModelLike, fb: FeedbackConfig, axis: Axis) -> Array:
    """(a_1, a_2, a_3) [s, s², s³] of 1/T_0 − 1 of the realised nominal loop without delay."""
    cl = realised_closed_loop(model, fb, axis, nominal_pbar_bar(model), 0.0, 0)
    kv = fb.kappa(axis) * model.axis_params(axis, nominal_pbar_bar(model)).eta
    w = np.linspace(0.2 * kv / 24.0, 0.2 * kv, 24)
    z = np.exp(1j * w * fb.dt_s)
    n = cl.A.shape[0]
    t0 = np.array([(cl.C @ np.linalg.solve(zi * np.eye(n) - cl.A, cl.B))[0, 0] for zi in z])
    y = 1.0 / t0 - 1.0
    s = 1j * w
    basis = np.stack([s**k for k in range(1, ORDER + 2)], axis=1)  # one spare term for the fit
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return np.asarray(coef[:ORDER].real, dtype=float)


def inverse_coefficients(model: LPVModelLike, fb: FeedbackConfig, axis: Axis) -> Array:
    """(c_1, c_2, c_3) of 1/T(s) = 1 + c_1 s + c_2 s² + c_3 s³ + … (module docstring).

    The delay outside the realised loop is θ = τ (``model.transport_delay_s``) +
    ``fb.measurement_delay_s`` [s].
    """
    a1, a2, a3 = _inverse_coefficients_zero_delay(model, fb, axis)
    th = transport_delay_s(model) + fb.measurement_delay_s
    return np.array([a1, a2 + th * a1, a3 + th * a2 + 0.5 * th * th * a1])


def _derivatives(x: Array, dt: float) -> list[Array]:
    out, d = [], np.asarray(x, dtype=float)
    for _ in range(ORDER):
        d = np.gradient(d, dt) if d.size > 1 else np.zeros_like(d)
        out.append(d)
    return out


def prefilter_offset(
    model: LPVModelLike, fb: FeedbackConfig, setpoint_rad: Array, axis: Axis
) -> Array:
    """r_f − SP [rad] of one axis's planned set point ``setpoint_rad`` (zeros if
    ``fb.prefilter`` is ``"none"``)."""
    sp = np.asarray(setpoint_rad, dtype=float)
    if fb.prefilter == "none":
        return np.zeros_like(sp)
    c = inverse_coefficients(model, fb, axis)
    derivs = _derivatives(sp, fb.dt_s)
    return np.asarray(sum(ck * dk for ck, dk in zip(c, derivs, strict=True)), dtype=float)


def prefilter_offsets(
    model: LPVModelLike, fb: FeedbackConfig, alpha_rad: Array, beta_rad: Array
) -> tuple[Array, Array]:
    """(r_f − SP) [rad] of both axes, order (alpha, beta)."""
    sp = dict(zip(AXES, (alpha_rad, beta_rad), strict=True))
    out = [prefilter_offset(model, fb, sp[a], a) for a in AXES]
    return out[0], out[1]
