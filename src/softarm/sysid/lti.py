r"""The paper's third-order axis model as plain LTI data (eq. (13)).

.. math::

    G(s) = \frac{\eta}{T s + 1}\,\frac{1}{J s^2 + d s + k}
         = \frac{\eta}{T J s^3 + (T d + J) s^2 + (T k + d) s + k},

input Δp [bar], output angle [rad], inertia :math:`J = (m + M/4) R_0^2` [kg·m²]. The physical
state-space realisation uses the state :math:`x = (\theta, \dot\theta, \tau)` [rad, rad/s, N·m]:

.. math::

    \dot\tau = (\eta\,\Delta p - \tau) / T, \qquad
    J \ddot\theta = \tau - d\dot\theta - k\theta, \qquad y = \theta.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.signal import lfilter, ss2tf

from softarm.model.discretize import zoh
from softarm.model.params import AxisParams

FloatArray = npt.NDArray[np.float64]


def denominator(p: AxisParams, inertia_kg_m2: float) -> FloatArray:
    """Denominator coefficients, highest power of s first: ``[T J, T d + J, T k + d, k]``."""
    j = inertia_kg_m2
    return np.array([p.T * j, p.T * p.d + j, p.T * p.k + p.d, p.k])


def frf(p: AxisParams, inertia_kg_m2: float, s: npt.ArrayLike) -> npt.NDArray[np.complex128]:
    """Evaluate :math:`G(s)` at the complex points ``s`` [rad/s] (array shaped like ``s``)."""
    ss = np.asarray(s, dtype=complex)
    j = inertia_kg_m2
    return np.asarray(p.eta / ((p.T * ss + 1.0) * (j * ss**2 + p.d * ss + p.k)), dtype=complex)


def state_space(
    p: AxisParams, inertia_kg_m2: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Physical realisation ``(A, B, C, D)`` with state ``(θ, θ̇, τ)`` (see module docstring)."""
    j = inertia_kg_m2
    a = np.array(
        [[0.0, 1.0, 0.0], [-p.k / j, -p.d / j, 1.0 / j], [0.0, 0.0, -1.0 / p.T]], dtype=float
    )
    b = np.array([[0.0], [0.0], [p.eta / p.T]])
    c = np.array([[1.0, 0.0, 0.0]])
    d = np.zeros((1, 1))
    return a, b, c, d


def simulate_zoh(p: AxisParams, inertia_kg_m2: float, u: npt.ArrayLike, dt: float) -> FloatArray:
    """Exact sampled response to an input held by a zero-order hold, zero initial state.

    ``y[k]`` is the angle at ``t = k dt`` when ``u[k]`` is held over ``[k dt, (k+1) dt)``. Uses
    ``scipy.signal.lfilter`` on the exactly discretised transfer function (no interpolation).
    """
    ad, bd, cd, dd = zoh(*state_space(p, inertia_kg_m2), dt)
    num, den = ss2tf(ad, bd, cd, dd)
    return np.asarray(lfilter(num[0], den, np.asarray(u, dtype=float)), dtype=float)
