r"""The minimum-time bound the valves allow for a rest-to-rest move (identified model, any control).

Problem
-------
One axis :math:`i` of the identified model at the operating stiffness :math:`\bar p` and load
:math:`m` (paper eq. (13)), state :math:`x = (\theta, \dot\theta, \tau)`:

.. math::

    J \ddot\theta + d_i \dot\theta + k_i \theta = \tau, \qquad
    T_i \dot\tau + \tau = \eta_i\, \Delta p_i, \qquad J = (m + M/4) R_0^2,

driven by the decoupled pressure difference :math:`\Delta p_i = c_i^\top p` of the three bellows
pressures :math:`p = (p_A, p_B, p_C)` [bar] (:math:`c_i` the row of the lever matrix
:math:`C = [c_A\ c_B\ c_C]` of :mod:`softarm.arm_spec`; eq. (7) for the paper's placement). The
arm starts at rest at :math:`\theta_0` and must be at rest at :math:`\theta_1`
(:math:`\dot\theta = 0`, :math:`\tau = k_i\theta_1 = \eta_i \Delta p_i`, so it stays there
with the pressures held). What the valves allow is, for every bellows and all t:

.. math::

    -r_v \le \dot p_X \le r_f, \qquad \bar p \le p_X \le p_{max}, \qquad
    |\Delta p_i| \le \Delta p_{lim},

with the filling and venting rates :math:`r_f, r_v` [bar/s] (``learning.valve_fill_rate_bar_s``,
``learning.valve_rate_bar_s``: the user's statement of the valve capacity, e.g. choked flow
:math:`\dot p_{max} = \kappa R T \dot m_{max} / V` into a bellows of volume V),
:math:`p_{max}` = ``safety.max_pressure_bar`` and :math:`\Delta p_{lim}` = ``control.dp_limit_bar``
(when the user caps the controller; without the cap the bellows bounds alone limit Δp, which is
exactly the controller's derived output limit, :mod:`softarm.control.dp_region`).
The start pressures are the Delta Representation's at rest, :math:`\xi(\bar p, \Delta p_0,
\Delta p_{other})`. :func:`move_bound` returns the least time :math:`T^*` for which such a
pressure trajectory exists.

Assumptions (why it is a bound)
-------------------------------
* It is a **relaxation** of what the stack does, so no controller on this arm does better: the
  bellows pressures are free within the limits (the stack keeps :math:`\min p = \bar p` through
  ξ; the bound also admits raising the low bellows while the high one vents), the other axis'
  Δp is free, there is no tracking error, no noise and no transport delay (a delay shifts a
  periodic cycle but does not lengthen it).
* The identified linear model at :math:`\bar p` holds along the move, and gravity does not load
  the moved axis (true for α of the ``upright`` and ``hanging`` arms; refused otherwise).
* Pressures are piecewise linear between samples of ``dt_s`` (the valves' rates are then met
  exactly); :math:`T^* = N^* \cdot dt` with the least feasible N. Restricting to such inputs
  can only lengthen the optimum, by at most a sample per switch of the rate: the bound converges
  from above as dt → 0 (1 ms default, the inner loop's period: the test halves dt and checks it
  moves less than 2 ms).

Method
------
First-order-hold exact discretisation of the model (the input is linear between samples):
:math:`x_{k+1} = \Phi x_k + \Gamma_0 \Delta p_k + \Gamma_1 \Delta p_{k+1}` from
:math:`\exp\bigl(\begin{smallmatrix} A & B & 0 \\ 0 & 0 & 1/dt \\ 0 & 0 & 0 \end{smallmatrix}
\bigr)dt`; feasibility of horizon N is a sparse linear programme (HiGHS) in
:math:`(p_0 \dots p_N, x_1 \dots x_N)`; N* is found by doubling, then bisection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import linprog

from softarm.allocation import BellowsGeometry, xi
from softarm.arm_spec import gravity_torque_factors
from softarm.model.lpv import LPVModel
from softarm.model.params import AXES, Axis

Array = NDArray[np.float64]
MAX_HORIZON_S = 10.0
#: HiGHS's primal feasibility tolerance [bar, rad]: every limit holds to it (rates to it / dt).
FEAS_TOL = 1e-9


@dataclass(frozen=True)
class ValveLimits:
    """What the valves and the safety limits allow a bellows pressure [bar, bar/s]."""

    fill_rate_bar_s: float
    vent_rate_bar_s: float
    max_pressure_bar: float
    dp_limit_bar: float | None = None

    def __post_init__(self) -> None:
        for name, v in vars(self).items():
            if v is None and name == "dp_limit_bar":
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"ValveLimits.{name} must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class MoveBound:
    """The least time of a rest-to-rest move and the pressure trajectory that attains it.

    Attributes
    ----------
    time_s : float
        :math:`T^* = N^* dt` [s].
    dt_s : float
        Sample time of the pressure trajectory [s].
    pressures_bar : ndarray, shape (N* + 1, 3)
        Bellows pressures (p_A, p_B, p_C) at the samples [bar].
    angle_rad : ndarray, shape (N* + 1,)
        The model's angle at the samples [rad].
    """

    time_s: float
    dt_s: float
    pressures_bar: Array
    angle_rad: Array


def _check(name: str, v: float, lo: float, hi: float) -> float:
    if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} must be a finite number in [{lo:g}, {hi:g}], got {v!r}")
    return float(v)


def foh(a: Array, b: Array, dt: float) -> tuple[Array, Array, Array]:
    """(Φ, Γ0, Γ1) of :math:`x_{k+1} = Φ x_k + Γ_0 u_k + Γ_1 u_{k+1}`, u linear in between."""
    n = a.shape[0]
    z = np.zeros((n + 2, n + 2))
    z[:n, :n], z[:n, n] = a, b
    z[n, n + 1] = 1.0 / dt
    e = sla.expm(z * dt)
    return e[:n, :n], e[:n, n] - e[:n, n + 1], e[:n, n + 1]


def _feasible(
    n: int,
    plant: tuple[Array, Array, Array],
    ends: tuple[Array, Array, float, Array],
    c: Array,
    lim: ValveLimits,
    pbar: float,
    dt: float,
) -> Array | None:
    """Pressures (n+1, 3) and states (n+1, 3) of a feasible horizon n, or None."""
    phi, g0, g1 = plant
    x0, x1, u1, p0 = ends
    npv, nx = 3 * (n + 1), 3 * n  # p_0..p_n, then x_1..x_n
    rows, cols, vals, rhs = [], [], [], []
    r = 0

    def put(row: int, col: int, v: float) -> None:
        rows.append(row)
        cols.append(col)
        vals.append(v)

    for k in range(n):  # x_{k+1} - Φ x_k - Γ0 c·p_k - Γ1 c·p_{k+1} = 0 (x_0 known)
        for i in range(3):
            put(r + i, npv + 3 * k + i, 1.0)
            for j in range(3):
                if k > 0:
                    put(r + i, npv + 3 * (k - 1) + j, -phi[i, j])
                put(r + i, 3 * k + j, -g0[i] * c[j])
                put(r + i, 3 * (k + 1) + j, -g1[i] * c[j])
            rhs.append(float(phi[i] @ x0) if k == 0 else 0.0)
        r += 3
    for i in range(3):  # start pressures
        put(r + i, i, 1.0)
        rhs.append(float(p0[i]))
    for i in range(3):  # end state
        put(r + 3 + i, npv + 3 * (n - 1) + i, 1.0)
        rhs.append(float(x1[i]))
    for i in range(3):  # end Δp: the end state is held
        put(r + 6, 3 * n + i, float(c[i]))
    rhs.append(u1)
    r += 7
    a_eq = sp.csr_matrix((vals, (rows, cols)), shape=(r, npv + nx))
    d = sp.diags([-np.ones(3 * n), np.ones(3 * n)], [0, 3], shape=(3 * n, npv))  # p_{k+1} - p_k
    up = [np.full(3 * n, lim.fill_rate_bar_s * dt)]
    down = [np.full(3 * n, lim.vent_rate_bar_s * dt)]
    rate_dp = d
    if lim.dp_limit_bar is not None:  # the user's cap |Δp_k| ≤ Δp_lim
        rate_dp = sp.vstack([d, sp.kron(sp.eye(n + 1), c.reshape(1, 3))])
        up.append(np.full(n + 1, lim.dp_limit_bar))
        down.append(np.full(n + 1, lim.dp_limit_bar))
    zero = sp.csr_matrix((rate_dp.shape[0], nx))
    a_ub = sp.vstack([sp.hstack([rate_dp, zero]), sp.hstack([-rate_dp, zero])]).tocsr()
    res = linprog(
        np.zeros(npv + nx),
        A_ub=a_ub,
        b_ub=np.concatenate(up + down),
        A_eq=a_eq,
        b_eq=np.array(rhs),
        bounds=[(pbar, lim.max_pressure_bar)] * npv + [(None, None)] * nx,
        method="highs-ipm",
        options={"primal_feasibility_tolerance": FEAS_TOL},
    )
    return np.asarray(res.x, dtype=float) if res.status == 0 else None


def move_bound(
    model: LPVModel,
    limits: ValveLimits,
    *,
    axis: Axis,
    start_deg: float,
    end_deg: float,
    pbar_bar: float,
    mass_kg: float,
    geometry: BellowsGeometry | None = None,
    gravity_dir: tuple[float, float, float] = (-1.0, 0.0, 0.0),
    other_deg: float = 0.0,
    dt_s: float = 1e-3,
) -> MoveBound:
    """Least time [s] of the rest-to-rest move ``start_deg`` → ``end_deg`` of ``axis``.

    Parameters
    ----------
    model : LPVModel
        The identified model (η, T, d, k at ``pbar_bar``; J from M, R0 and ``mass_kg``).
    limits : ValveLimits
        Valve rates, bellows and Δp limits.
    axis : {"alpha", "beta"}
        The moved axis; ``other_deg`` is the other axis' angle [deg] (gravity check only).
    start_deg, end_deg : float
        Angles of the rest poses [deg], within ±90.
    pbar_bar : float
        Stiffness level [bar], inside the model's range; the lower bellows bound.
    mass_kg : float
        Load [kg] in [0, 5].
    geometry : BellowsGeometry, optional
        Bellows placement (default the paper's).
    gravity_dir : 3 floats
        Unit gravity direction in the base frame (:func:`softarm.arm_spec.gravity_direction`).
    dt_s : float
        Sample time of the pressure trajectory [s] in [1e-4, 0.05].

    Raises
    ------
    ValueError
        Bad input (naming it), gravity loading the moved axis, an end pose the limits cannot
        hold, or no feasible move within 10 s.
    """
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, got {axis!r}")
    th0 = math.radians(_check("start_deg", start_deg, -90, 90))
    th1 = math.radians(_check("end_deg", end_deg, -90, 90))
    oth = math.radians(_check("other_deg", other_deg, -90, 90))
    dt = _check("dt_s", dt_s, 1e-4, 0.05)
    _check("mass_kg", mass_kg, 0.0, 5.0)
    lo, hi = model.pbar_range_bar
    pbar = _check("pbar_bar", pbar_bar, lo, hi)
    for q in np.linspace(th0, th1, 7):
        a_, b_ = (q, oth) if axis == "alpha" else (oth, q)
        if abs(gravity_torque_factors(a_, b_, gravity_dir)[AXES.index(axis)]) > 1e-9:
            raise ValueError(
                f"gravity loads {axis} along the move (arm.orientation): the bound assumes the "
                "moved axis is not gravity-loaded (alpha of an upright or hanging arm)"
            )
    geo = geometry or BellowsGeometry()
    c = np.asarray(geo.levers[AXES.index(axis)], dtype=float)
    prm = model.axis_params(axis, pbar)
    j = model.inertia(mass_kg)
    u0, u1 = prm.k * th0 / prm.eta, prm.k * th1 / prm.eta
    for name, u in (("start_deg", u0), ("end_deg", u1)):
        if limits.dp_limit_bar is not None and abs(u) > limits.dp_limit_bar:
            raise ValueError(f"{name}: holding it needs |Δp| = {abs(u):.3g} bar > dp_limit")
    pk = xi(pbar, u0, 0.0, geo) if axis == "alpha" else xi(pbar, 0.0, u0, geo)
    p0 = np.array([float(v) for v in pk])
    if p0.max() > limits.max_pressure_bar:
        raise ValueError(f"start_deg: its bellows pressure {p0.max():.3g} bar > max_pressure")
    a = np.array([[0.0, 1.0, 0.0], [-prm.k / j, -prm.d / j, 1.0 / j], [0.0, 0.0, -1.0 / prm.T]])
    b = np.array([0.0, 0.0, prm.eta / prm.T])
    plant = foh(a, b, dt)
    x0, x1 = np.array([th0, 0.0, prm.k * th0]), np.array([th1, 0.0, prm.k * th1])

    if th0 == th1:
        return MoveBound(0.0, dt, p0.reshape(1, 3), np.array([th0]))

    def solve(n: int) -> Array | None:
        return _feasible(n, plant, (x0, x1, u1, p0), c, limits, pbar, dt)

    lo_n, hi_n, best = 0, 1, solve(1)  # lo_n infeasible, hi_n feasible
    while best is None:
        lo_n, hi_n = hi_n, 2 * hi_n
        if hi_n * dt > MAX_HORIZON_S:
            raise ValueError(f"no feasible move within {MAX_HORIZON_S:g} s under the limits")
        best = solve(hi_n)
    while hi_n - lo_n > 1:
        mid = (lo_n + hi_n) // 2
        sol = solve(mid)
        lo_n, hi_n, best = (lo_n, mid, sol) if sol is not None else (mid, hi_n, best)
    n = hi_n
    p = best[: 3 * (n + 1)].reshape(n + 1, 3)
    th = np.concatenate([[th0], best[3 * (n + 1) :].reshape(n, 3)[:, 0]])
    return MoveBound(n * dt, dt, p, th)
