"""Discrete PID pressure loop (one per bellows), run at the inner rate (1 kHz).

At inner tick k with setpoint :math:`r_k` and measured pressure :math:`y_k` [bar]:

.. math::

    e_k &= r_k - y_k \\
    \\dot y^f_k &= \\dot y^f_{k-1} + \\frac{h}{\\tau_d + h}
        \\Bigl(\\frac{y_k - y_{k-1}}{h} - \\dot y^f_{k-1}\\Bigr)
        \\quad\\text{(derivative on measurement, first-order filter)} \\\\
    w_k &= K_p e_k + I_{k-1} - K_d \\dot y^f_k, \\qquad
        v_k = w_k \\text{ if } w_k \\ge 0 \\text{ else } g_{ex} w_k \\\\
    u_k &= \\operatorname{clip}(v_k, -u_{max}, u_{max}) \\\\
    I_k &= \\operatorname{clip}(I_{k-1} + K_i h e_k, -u_{max}, u_{max})
        \\quad\\text{unless } v_k \\text{ is saturated and } e_k \\text{ drives it further}

**Fill ceiling.** With a ceiling :math:`p_c` (the board's setpoint clamp,
``safety.max_pressure_bar``) and a lead :math:`t_c` [s], the loop does not fill once the
pressure it predicts one valve-closing time ahead reaches the ceiling:

.. math::

    y_k + t_c \\dot y^f_k \\ge p_c \\;\\Rightarrow\\; u_k \\leftarrow \\min(u_k, 0),
    \\quad I_k \\text{ does not grow.}

The setpoint clamp alone bounds the *setpoint*, not the chamber: a fill that the integrator
carries past the setpoint while the moving arm changes the bellows' volume overshoots it by
15-20 % of the last rise (docs/twin.md). :math:`t_c` is the valve's closing time: the flow a
closing spool still lets through, as a time at the present rate; for a second-order spool
(natural frequency :math:`\\omega_n`, damping :math:`\\zeta`) the integral of its closing
step response is :math:`2\\zeta/\\omega_n`, 2.2 ms at 100 Hz and 0.7.

The exhaust gain :math:`g_{ex}` compensates the valve's flow asymmetry: exhausting to the
atmosphere from 1-2 bar is several times slower than charging from a 5 bar supply, so the
negative branch gets a larger gain and the loop has a similar time constant both ways (the
paper's first-order lag T of the driving torque).

The output :math:`u_k` is the valve spool command in [-1, 1] (+1 fully open to supply, -1 fully
open to exhaust), held over [k h, (k+1) h). Integration is conditional (clamping anti-windup):
the integrator neither grows while the output is saturated in the direction of the error nor
exceeds the output range. On the first call the derivative filter starts at zero.

The step is a numba-compiled function on plain arrays so the simulated valve board (the twin's
1 kHz hot path) and the Python side share the one implementation.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numpy.typing import NDArray

#: Layout of the gains vector.
KP, KI, KD, TAU_D, U_MAX, H, G_EX, P_CEIL, T_LEAD = range(9)
#: Layout of the per-loop state vector.
S_INT, S_DFILT, S_PREV, S_INIT = range(4)
STATE_SIZE = 4


def make_gains(
    kp: float,
    ki: float,
    kd: float,
    tau_d: float,
    u_max: float,
    dt: float,
    exhaust_gain: float = 1.0,
    ceiling_bar: float = np.inf,
    ceiling_lead_s: float = 0.0,
) -> NDArray[np.float64]:
    """Pack PID gains: K_p [1/bar], K_i [1/(bar·s)], K_d [s/bar], τ_d [s], u_max, h [s], g_ex,
    the fill ceiling p_c [bar] (``inf``: none) and its lead t_c [s]."""
    if dt <= 0 or tau_d <= 0 or u_max <= 0 or exhaust_gain <= 0 or ceiling_lead_s < 0:
        raise ValueError(
            "pressure PID needs dt > 0, derivative_tau_s > 0, output_limit > 0, exhaust_gain > 0,"
            " ceiling_lead_s >= 0"
        )
    return np.array(
        [kp, ki, kd, tau_d, u_max, dt, exhaust_gain, ceiling_bar, ceiling_lead_s],
        dtype=np.float64,
    )


def initial_state() -> NDArray[np.float64]:
    """A fresh PID state (integrator zero, filter not yet initialised)."""
    return np.zeros(STATE_SIZE)


@nb.njit(cache=True, error_model="numpy")
def pid_step(
    gains: NDArray[np.float64], state: NDArray[np.float64], sp: float, meas: float
) -> float:
    """One PID tick; updates ``state`` in place and returns the spool command u_k."""
    h = gains[H]
    u_max = gains[U_MAX]
    if state[S_INIT] == 0.0:
        state[S_PREV] = meas
        state[S_DFILT] = 0.0
        state[S_INIT] = 1.0
    raw_rate = (meas - state[S_PREV]) / h
    state[S_DFILT] += h / (gains[TAU_D] + h) * (raw_rate - state[S_DFILT])
    state[S_PREV] = meas
    e = sp - meas
    v = gains[KP] * e + state[S_INT] - gains[KD] * state[S_DFILT]
    if v < 0.0:
        v *= gains[G_EX]
    u = min(max(v, -u_max), u_max)
    windup = (v > u_max and e > 0.0) or (v < -u_max and e < 0.0)
    over = meas + gains[T_LEAD] * state[S_DFILT] - gains[P_CEIL]
    if over >= 0.0:
        u = min(u, max(-gains[G_EX] * gains[KP] * over, -u_max))
        windup = windup or e > 0.0
    if not windup:
        i_new = state[S_INT] + gains[KI] * h * e
        state[S_INT] = min(max(i_new, -u_max), u_max)
    return u
