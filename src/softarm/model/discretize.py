r"""Exact zero-order-hold discretisation of a continuous-time state-space model.

For :math:`\dot x = A x + B u`, :math:`y = C x + D u` with the input held constant over each sample
interval :math:`[k\,\Delta t, (k+1)\,\Delta t)`, the sampled system is

.. math::

    x_{k+1} = A_d x_k + B_d u_k, \qquad y_k = C x_k + D u_k,

    \begin{bmatrix} A_d & B_d \\ 0 & I \end{bmatrix}
        = \exp\left(\begin{bmatrix} A & B \\ 0 & 0 \end{bmatrix} \Delta t\right).

The augmented matrix exponential gives :math:`A_d = e^{A\Delta t}` and
:math:`B_d = \int_0^{\Delta t} e^{A\tau}\,d\tau\, B` in one step, without inverting :math:`A`
(so integrators and singular :math:`A` are handled).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

FloatArray = npt.NDArray[np.float64]


def zoh(
    A: npt.ArrayLike, B: npt.ArrayLike, C: npt.ArrayLike, D: npt.ArrayLike, dt: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Exact ZOH discretisation ``(A_d, B_d, C, D)`` at sample time ``dt`` [s].

    Parameters
    ----------
    A, B, C, D : array_like
        Continuous-time matrices of shapes (n, n), (n, m), (p, n), (p, m).
    dt : float
        Sample time [s], > 0.

    Returns
    -------
    Ad, Bd, Cd, Dd : ndarray
        Discrete-time matrices; ``Cd = C`` and ``Dd = D`` for a ZOH input.

    Raises
    ------
    ValueError
        If ``dt`` is not a positive finite number or the shapes are inconsistent.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite sample time [s], got {dt!r}")
    a = np.atleast_2d(np.asarray(A, dtype=float))
    b = np.asarray(B, dtype=float)
    b = b.reshape(-1, 1) if b.ndim == 1 else np.atleast_2d(b)
    c = np.atleast_2d(np.asarray(C, dtype=float))
    d = np.atleast_2d(np.asarray(D, dtype=float))
    n = a.shape[0]
    m = b.shape[1]
    if a.shape != (n, n) or b.shape[0] != n or c.shape[1] != n or d.shape != (c.shape[0], m):
        raise ValueError(f"inconsistent shapes: A {a.shape}, B {b.shape}, C {c.shape}, D {d.shape}")
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    phi = expm(aug * dt)
    return phi[:n, :n].copy(), phi[:n, n:].copy(), c.copy(), d.copy()


def discrete_frf(
    Ad: npt.ArrayLike,
    Bd: npt.ArrayLike,
    Cd: npt.ArrayLike,
    Dd: npt.ArrayLike,
    freq_hz: npt.ArrayLike,
    dt: float,
) -> npt.NDArray[np.complex128]:
    r"""Frequency response :math:`C (zI - A_d)^{-1} B_d + D` at :math:`z = e^{i 2\pi f \Delta t}`.

    Single-input single-output only; returns a complex array shaped like ``freq_hz``.
    """
    a = np.atleast_2d(np.asarray(Ad, dtype=float))
    b = np.asarray(Bd, dtype=float).reshape(-1, 1)
    c = np.asarray(Cd, dtype=float).reshape(1, -1)
    d = float(np.asarray(Dd, dtype=float).reshape(-1)[0])
    f = np.asarray(freq_hz, dtype=float)
    z = np.exp(2j * np.pi * f.ravel() * dt)
    eye = np.eye(a.shape[0])
    out = np.array([(c @ np.linalg.solve(zk * eye - a, b))[0, 0] + d for zk in z])
    return out.reshape(f.shape)
