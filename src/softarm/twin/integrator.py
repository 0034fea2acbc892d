r"""Time integration of one inner tick (compiled): exact for the linear parts, explicit for the
rest.

Over a step of length h the valve commands u are held, so two parts of the state are linear
with constant input and are integrated exactly:

* **spools** (second order, ω_s = 2π f_s, ζ_s): with e = s − u,

  .. math::

      \begin{pmatrix} e \\ \dot e \end{pmatrix}(t + \tau) = \Phi(\tau)
      \begin{pmatrix} e \\ \dot e \end{pmatrix}(t),\qquad
      \Phi(\tau) = e^{-\zeta\omega\tau}\begin{pmatrix}
          C + \zeta\omega S & S \\ -\omega^2 S & C - \zeta\omega S\end{pmatrix}

  with C = cos ω_d τ, S = sin(ω_d τ)/ω_d, ω_d = ω √(1 − ζ²) (cosh/sinh for ζ > 1, C = 1,
  S = τ for ζ = 1). This is the stiffest mode of the twin (ω_s h = 0.63 at 100 Hz and 1 kHz,
  6.3 at the 1 kHz allowed by the parameters, where an explicit RK4 step is unstable);
  exactly, it is stable and free of error at any rate.
* **cup vacuum** (first order toward the command's target v with time constant τ_v, the
  ejection's 3 ms the fastest): p_v ← v + (p_v − v) e^{−h/τ_v}.

Everything else (link angles and rates, flexible mode, axial slide, Prony branches, chamber
pressures) is advanced by one classical RK4 step with the spools at their exact values at the
stage times t, t + h/2, t + h:

.. math::

    k_1 = f(x_0, s(t)),\quad k_2 = f(x_0 + \tfrac{h}{2} k_1, s(t + \tfrac{h}{2})),\quad
    k_3 = f(x_0 + \tfrac{h}{2} k_2, s(t + \tfrac{h}{2})),\quad
    k_4 = f(x_0 + h k_3, s(t + h)),\\
    x_1 = x_0 + \tfrac{h}{6}(k_1 + 2 k_2 + 2 k_3 + k_4).

Its fastest modes are the 20 Hz flexible mode (ω h = 0.13) and the chambers' laminar flow
(about 120 s⁻¹, λ h = 0.12); RK4's local error there is (ω h)⁵/120 ≈ 3·10⁻⁷. A second-order
scheme (Heun) halves the evaluations, but drifts the undamped energy by 3·10⁻⁴ over the tests'
few seconds (RK4: below 10⁻⁶) and misses the paper's linear model by more than 10⁻⁶ rad, so it
is not used. The explicit RK4 step of the spool (ω_s h = 0.63, the old scheme) was the largest
integration error at h = 1 ms: with the spools exact, the angles over the 20 s bench schedule
stay within 0.036° of a 16-substep reference instead of 0.14° (``benchmarks/twin_accuracy.py``,
docs/twin.md, Numerics); what is left comes from the state's kinks (spool deadband and stops,
the flow function's branches, limit springs).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin.mechanics import rhs

F64 = NDArray[np.float64]


@nb.njit(cache=True, error_model="numpy")
def spool_propagator(w: float, zeta: float, tau: float, out: F64) -> None:
    """Entries (Φ₀₀, Φ₀₁, Φ₁₀, Φ₁₁) of the spool's state transition over ``tau`` [s]."""
    sig = zeta * w
    disc = 1.0 - zeta * zeta
    if disc > 0.0:
        wd = w * math.sqrt(disc)
        c = math.cos(wd * tau)
        s = math.sin(wd * tau) / wd
    elif disc < 0.0:
        wd = w * math.sqrt(-disc)
        c = math.cosh(wd * tau)
        s = math.sinh(wd * tau) / wd
    else:
        c = 1.0
        s = tau
    e = math.exp(-sig * tau)
    out[0] = e * (c + sig * s)
    out[1] = e * s
    out[2] = -e * w * w * s
    out[3] = e * (c - sig * s)


@nb.njit(cache=True, error_model="numpy", inline="always")
def spool_at(x: F64, u: F64, phi: F64, o: int, out: F64) -> None:
    """Spool positions and rates after the propagator ``phi[o : o + 4]`` from ``x`` with ``u``
    held (an offset rather than a view: a view costs a reference count in the hot loop)."""
    for i in range(3):
        e = x[Ly.X_SPOOL + i] - u[i]
        de = x[Ly.X_DSPOOL + i]
        out[Ly.X_SPOOL + i] = u[i] + phi[o] * e + phi[o + 1] * de
        out[Ly.X_DSPOOL + i] = phi[o + 2] * e + phi[o + 3] * de


@nb.njit(cache=True, error_model="numpy", inline="always")
def rk4_step(
    x: F64,
    p: F64,
    c: F64,
    u: F64,
    load: float,
    on_tray: float,
    p_sup: float,
    vac_target: float,
    vac_decay: float,
    tna: float,
    tnb: float,
    h: float,
    phi: F64,
    k1: F64,
    k2: F64,
    k3: F64,
    k4: F64,
    tmp: F64,
) -> None:
    """One step of length h in place: spools and vacuum exact (``phi`` holds Φ(h/2) then
    Φ(h), ``vac_decay`` = e^{−h/τ_v}; ``c`` the constants of
    :func:`~softarm.twin.mechanics.derive`), the rest by classical RK4 with the spools at their
    exact stage values; ``k1`` … ``k4`` the stage derivatives, ``k4`` the derivative at the
    end of the step (the gripper's holding-force check reads its accelerations)."""
    n = x.shape[0]
    pv0 = x[Ly.X_PVAC]
    # one call site of rhs for the four stages: numba inlines it (and this step into the tick
    # loop), one copy of its code instead of four (compile time)
    for st in range(4):
        ks = k1 if st == 0 else (k2 if st == 1 else (k3 if st == 2 else k4))
        rhs(x if st == 0 else tmp, ks, p, c, u, load, on_tray, p_sup, vac_target, 1.0, tna, tnb)
        if st < 3:
            f = 0.5 * h if st < 2 else h
            for i in range(n):
                tmp[i] = x[i] + f * ks[i]
            spool_at(x, u, phi, 0 if st < 2 else 4, tmp)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    for i in range(6):
        x[Ly.X_SPOOL + i] = tmp[Ly.X_SPOOL + i]
    x[Ly.X_PVAC] = vac_target + (pv0 - vac_target) * vac_decay
    for i in range(3):
        s = x[Ly.X_SPOOL + i]
        if s > 1.0 or s < -1.0:
            x[Ly.X_SPOOL + i] = 1.0 if s > 0.0 else -1.0
            x[Ly.X_DSPOOL + i] = 0.0


@nb.njit(cache=True, error_model="numpy")
def spool_constants(p: F64, hs: float, phi: F64) -> None:
    """Φ(hs/2) and Φ(hs) of the packed spool (ω_s = ``SP_W``, ζ_s = ``SP_Z``) into ``phi``."""
    spool_propagator(p[P.SP_W], p[P.SP_Z], 0.5 * hs, phi[0:4])
    spool_propagator(p[P.SP_W], p[P.SP_Z], hs, phi[4:8])
