r"""The tracking floor under the valves' limits: the least max error any input can reach (an LP).

Problem
-------
Both axes of the identified model at the trajectory's stiffness :math:`\bar p` and load m
(paper eq. (13)), state :math:`x_a = (\theta_a, \dot\theta_a, \tau_a)`,

.. math::

    J \ddot\theta_a + d_a \dot\theta_a + k_a \theta_a = \tau_a + \tau_{g,a}(t), \qquad
    T_a \dot\tau_a + \tau_a = \eta_a\, \Delta p_a, \qquad \Delta p = C p,

driven by the three bellows pressures :math:`p = (p_A, p_B, p_C)` [bar] through the lever
matrix C (:class:`softarm.allocation.BellowsGeometry`); :math:`\tau_{g,a}(t)` is gravity's
torque along the *reference* (:func:`softarm.arm_spec.gravity_torque_factors`, exact to first
order about it). The arm starts at rest at the reference's first pose. The pressures are
piecewise linear on a grid of ``dt_s`` (first-order-hold exact discretisation, as in
:mod:`softarm.control.min_time`) and must satisfy, for every bellows and sample,

.. math::

    \bar p_k \le p_{X,k} \le p_{max}, \quad |\Delta p_{a,k}| \le \Delta p_{lim}, \quad
    -r_v\, dt \le p_{X,k+1} - p_{X,k} \le r_f\, dt,

the same limits as the constrained learning (:class:`~softarm.ilc.constrained_rows.
ActuationLimits`: ``safety.max_pressure_bar``, ``control.dp_limit_bar``, the valve rates
``learning.valve_rate_bar_s`` / ``valve_fill_rate_bar_s``, minus its margin if given). The LP

.. math::

    s^* = \min s \quad\text{s.t.}\quad |y_{SP,a}(t_k) - \theta_a(t_k)| \le w_a s
    \ \ \forall k \in \mathcal K,\ a \in \{\alpha, \beta\}

(:math:`\mathcal K` the weighted samples, e.g. all but the pre-roll) gives the least max error
:math:`w_a s^*` [rad] of each axis. With ``w = (1.5°, 1.0°)`` the target is reachable (on the
model) iff :math:`s^* \le 1`.

Two variants
------------
* ``allocation="free"``: the pressures are free within the limits. A *relaxation* of any
  controller (no tracking error of the pressure loop, no noise, no delay): no controller on this
  model does better, so :math:`s^*` is a floor.
* ``allocation="delta"``: the stack's Delta Representation, :math:`\min_X p_X = \bar p` at
  every sample (:func:`softarm.allocation.xi`: for any placement the unique pressures with
  :math:`Cp = \Delta p` and lowest bellows at :math:`\bar p`). That is not convex; it is an LP for
  a fixed schedule of which bellows is lowest. The schedules searched are the reference's own
  sequence of lowest bellows (ξ of the static Δp holding each reference sample), with every
  switch moved by up to ``SCAN`` samples either way (all combinations). The least
  :math:`s^*` over them is *achievable* by the stack's allocation on the model, so the optimum
  over all schedules lies between the ``free`` floor and it; it is what the learning, whose
  corrections all pass through ξ, can  at best reach on the model.

Solved by HiGHS' interior point (``scipy.optimize.linprog``; its dual simplex stalls on some
schedules), sparse, O(N) rows.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import linprog

from softarm.allocation import BellowsGeometry, xi
from softarm.arm_spec import gravity_torque_factors
from softarm.control.min_time import ValveLimits, foh
from softarm.model.lpv import LPVModel
from softarm.model.params import AXES
from softarm.model.valve_rates import ValveRates

Array = NDArray[np.float64]
ALLOCATIONS = ("free", "delta")
#: ± samples around the reference's own switch of the lowest bellows that the ξ search tries
SCAN = 6


@dataclass(frozen=True)
class Floor:
    """The least weighted max error and the input that attains it.

    Attributes
    ----------
    s : float
        :math:`s^*` (dimensionless; the max error of axis a is ``w_a s``).
    max_error_rad : dict
        Max |error| over the weighted samples per axis [rad] of the optimal input.
    pressures_bar : ndarray, shape (M + 1, 3)
        Bellows pressures on the fine grid [bar].
    angle_rad : dict
        Model angle at the trajectory samples per axis [rad].
    schedule : tuple
        ``((bellows, first fine step), ...)``: which bellows is lowest from when (``delta``).
    """

    s: float
    max_error_rad: dict[str, float]
    pressures_bar: Array
    angle_rad: dict[str, Array]
    schedule: tuple[tuple[int, int], ...] = ()


def _plant(model: LPVModel, pbar: float, mass: float, dt: float) -> list[tuple[Array, ...]]:
    """Per axis FOH (Φ, Γ0, Γ1) with inputs (Δp [bar], τ_g [N·m])."""
    j = model.inertia(mass)
    out: list[tuple[Array, ...]] = []
    for a in AXES:
        ss = model.to_state_space(a, pbar, mass)  # the model's physical realisation
        A = np.asarray(ss.A, dtype=float)
        B = np.column_stack([np.asarray(ss.B, dtype=float)[:, 0], [0.0, 1.0 / j, 0.0]])  # + τ_g
        cols = [foh(A, B[:, i], dt) for i in range(2)]  # min_time's first-order hold per input
        out.append((cols[0][0], *(np.column_stack([c[i] for c in cols]) for i in (1, 2))))
    return out


def tracking_floor(
    model: LPVModel,
    reference_rad: dict[str, Array],
    pbar_bar: float,
    limits: ValveLimits,
    *,
    weights_rad: Sequence[float],
    sample_dt_s: float,
    substeps: int = 4,
    weighted_from: int = 0,
    mass_kg: float = 0.0,
    geometry: BellowsGeometry | None = None,
    gravity_dir: Sequence[float] = (-1.0, 0.0, 0.0),
    allocation: str = "free",
    rest_from: int | None = None,
    rest_until: int = 0,
    monotone: bool = False,
    valve: ValveRates | None = None,
    pbar_path_bar: Array | None = None,
) -> Floor:
    """The least weighted max error of tracking ``reference_rad`` under ``limits`` (module doc).

    Parameters
    ----------
    model : LPVModel
        The identified model (η, T, d, k at ``pbar_bar``; J from ``mass_kg``).
    reference_rad : dict axis -> ndarray
        Reference samples 0..N [rad] at ``sample_dt_s``; sample 0 is the rest pose.
    pbar_bar : float
        Stiffness level [bar] (constant along the move), the bellows' lower bound.
    limits : ValveLimits
        Valve rates [bar/s], bellows and Δp limits [bar].
    weights_rad : 2 floats
        :math:`w_\\alpha, w_\\beta` > 0 [rad].
    sample_dt_s : float
        Period of the reference samples [s] (the outer rate).
    substeps : int
        Pressure grid points per sample (dt = sample_dt_s / substeps).
    weighted_from : int
        First weighted sample (the pre-roll before it is free).
    allocation : {"free", "delta"}
        Pressures free within the limits (a floor for any control), or the stack's ξ.
    rest_from : int, optional
        Sample from which the arm must be at rest at the reference's last pose (held there):
        a move that ends on time (used by :func:`shaped_reference`).
    rest_until : int
        The arm stays at rest at the first pose up to this sample (a move that starts on time).
    monotone : bool
        α moves monotonically from its first to its last pose (no counter-movement).
    valve : ValveRates, optional
        Identified rate limits per bellows, lines in the level (:mod:`softarm.model.valve_rates`)
        instead of ``limits``' two constants: :math:`p_{X,k+1} - p_{X,k} \\le r_{f,X}(p_{X,k})\\,
        dt` and :math:`p_{X,k} - p_{X,k+1} \\le r_{v,X}(p_{X,k})\\, dt`, still linear in p
        (each line's lower clip, far outside the measured levels, is not modelled).
    pbar_path_bar : ndarray, optional
        A planned stiffness path p̄(t_k) at the reference samples [bar]: the bellows' lower
        bound (and ξ's lowest bellows) follows it, linearly interpolated on the fine grid; the
        plant stays the model at ``pbar_bar`` (its p̄-dependence along the path is neglected).

    Raises
    ------
    ValueError
        Bad input (naming it), or no schedule is feasible.
    """
    if allocation not in ALLOCATIONS:
        raise ValueError(f"allocation must be one of {ALLOCATIONS}, got {allocation!r}")
    w = [float(v) for v in weights_rad]
    if len(w) != 2 or not all(math.isfinite(v) and v > 0 for v in w):
        raise ValueError(f"weights_rad must be two finite numbers > 0, got {weights_rad!r}")
    if not (isinstance(substeps, int) and 1 <= substeps <= 50):
        raise ValueError(f"substeps must be an integer in [1, 50], got {substeps!r}")
    ref: dict[str, Array] = {a: np.asarray(reference_rad[a], dtype=float) for a in AXES}
    n = ref["alpha"].size - 1
    if n < 1 or ref["beta"].size != n + 1 or not 0 <= weighted_from <= n:
        raise ValueError("reference_rad: alpha and beta need the same length >= 2")
    geo = geometry or BellowsGeometry()
    dt = sample_dt_s / substeps
    m = n * substeps
    amp = (model.link_mass_kg / 2 + mass_kg) * model.gravity_m_s2 * model.radius_m
    t_s = np.arange(m + 1) / substeps
    rf = {a: np.interp(t_s, np.arange(n + 1), ref[a]) for a in AXES}
    tg = (
        np.array(
            [
                gravity_torque_factors(x, y, gravity_dir)
                for x, y in zip(rf["alpha"], rf["beta"], strict=True)
            ]
        ).T
        * amp
    )
    prm = [model.axis_params(a, pbar_bar) for a in AXES]
    th0 = [ref[a][0] for a in AXES]
    tau0 = [p.k * q - g for p, q, g in zip(prm, th0, tg[:, 0], strict=True)]
    dp0 = [t / p.eta for t, p in zip(tau0, prm, strict=True)]
    p0 = np.array([float(v) for v in xi(pbar_bar, dp0[0], dp0[1], geo)])
    x0 = [np.array([q, 0.0, t]) for q, t in zip(th0, tau0, strict=True)]
    plant = _plant(model, pbar_bar, mass_kg, dt)
    rest = None
    if rest_from is not None:
        if not max(1, rest_until) <= rest_from <= n:
            raise ValueError(f"rest_from must be in [max(1, rest_until), {n}], got {rest_from!r}")
        x_end = [np.array([ref[a][-1], 0.0, p.k * ref[a][-1] - g])
                 for a, p, g in zip(AXES, prm, tg[:, -1], strict=True)]  # fmt: skip
        rest = (rest_from * substeps, x_end)
    if not 0 <= rest_until <= n:
        raise ValueError(f"rest_until must be in [0, {n}], got {rest_until!r}")
    hold = (rest_until * substeps, x0, monotone)
    lower: float | Array = pbar_bar
    if pbar_path_bar is not None:
        path = np.asarray(pbar_path_bar, dtype=float)
        if path.shape != (n + 1,) or not np.all(np.isfinite(path)):
            raise ValueError(f"pbar_path_bar must have {n + 1} finite samples, got {path.shape}")
        lower = np.interp(t_s, np.arange(n + 1), path)
    if allocation == "free":
        f = _solve(plant, geo.levers, x0, p0, tg, ref, w, (limits, valve), lower, dt, substeps,
                   weighted_from, None, rest, hold)  # fmt: skip
        if f is None:
            raise ValueError("the limits admit no input (infeasible start or end pose)")
        return f
    best: Floor | None = None
    seq = _static_sequence(model, ref, tg[:, ::substeps], pbar_bar, geo, prm)
    lo_k = hold[0] // substeps
    hi_k = n if rest is None else rest_from or n
    grids = [range(max(lo_k, k - SCAN), min(hi_k, k + SCAN) + 1) for _, k in seq[1:]]
    for ks in itertools.product(*grids):
        if any(k2 <= k1 for k1, k2 in itertools.pairwise(ks)):
            continue
        sched = tuple((low, k * substeps) for (low, _), k in zip(seq, (0, *ks), strict=True))
        f = _solve(plant, geo.levers, x0, p0, tg, ref, w, (limits, valve), lower, dt, substeps,
                   weighted_from, sched, rest, hold)  # fmt: skip
        if f is not None and (best is None or f.s < best.s):
            best = f
    if best is None:
        raise ValueError("no schedule of the lowest bellows is feasible under the limits")
    return best


def _static_sequence(
    model: LPVModel,
    ref: dict[str, Array],
    tg: Array,
    pbar: float,
    geo: BellowsGeometry,
    prm: list[Any],
) -> list[tuple[int, int]]:
    """The reference's own sequence of lowest bellows: ξ of the static Δp that holds each
    reference sample at rest, as (bellows, first sample) runs."""
    dp = [(p.k * ref[a] - g) / p.eta for a, p, g in zip(AXES, prm, tg, strict=True)]
    low = np.argmin(np.vstack([np.asarray(v) for v in xi(pbar, dp[0], dp[1], geo)]), axis=0)
    seq = [(int(low[0]), 0)]
    for k in range(1, low.size):
        if low[k] != seq[-1][0]:
            seq.append((int(low[k]), k))
    return seq


def _solve(
    plant: list[tuple[Array, ...]],
    levers: Array,
    x0: list[Array],
    p0: Array,
    tg: Array,
    ref: dict[str, Array],
    w: list[float],
    limv: tuple[ValveLimits, ValveRates | None],
    pbar: float | Array,
    dt: float,
    sub: int,
    k0: int,
    schedule: tuple[tuple[int, int], ...] | None,
    rest: tuple[int, list[Array]] | None = None,
    hold: tuple[int, list[Array], bool] = (0, [], False),
) -> Floor | None:
    """One LP: variables p_0..p_M (3 each), x_1..x_M (3 per axis), s; None if infeasible."""
    lim = limv[0]
    m = tg.shape[1] - 1
    npv, nxa = 3 * (m + 1), 3 * m
    ns = npv + 2 * nxa  # index of s
    eq_r: list[int] = []
    eq_c: list[int] = []
    eq_v: list[float] = []
    beq: list[float] = []
    r = 0

    def put(row: int, col: int, v: float) -> None:
        eq_r.append(row)
        eq_c.append(col)
        eq_v.append(float(v))

    for ai, (phi, g0, g1) in enumerate(plant):
        base = npv + ai * nxa
        c = levers[ai]
        for k in range(m):  # x_{k+1} = Φ x_k + Γ0 [c p_k, τg_k] + Γ1 [c p_{k+1}, τg_{k+1}]
            for i in range(3):
                put(r + i, base + 3 * k + i, 1.0)
                if k > 0:
                    for j in range(3):
                        put(r + i, base + 3 * (k - 1) + j, -phi[i, j])
                for j in range(3):
                    for kk, g in ((k, g0), (k + 1, g1)):
                        put(r + i, 3 * kk + j, -g[i, 0] * c[j])
                rhs = g0[i, 1] * tg[ai, k] + g1[i, 1] * tg[ai, k + 1]
                beq.append(rhs + (float(phi[i] @ x0[ai]) if k == 0 else 0.0))
            r += 3
    for i in range(3):  # start pressures
        put(r, i, 1.0)
        beq.append(float(p0[i]))
        r += 1
    pinned = [(k, x) for k in range(1, hold[0] + 1) for x in [hold[1]]]
    if rest is not None:  # at rest at the end pose from fine step rest[0] on (held there)
        pinned += [(k, rest[1]) for k in range(max(rest[0], 1), m + 1)]
    if pinned:
        for k, xs in pinned:
            for ai, x_end in enumerate(xs):
                for i in range(3):
                    put(r, npv + ai * nxa + 3 * (k - 1) + i, 1.0)
                    beq.append(float(x_end[i]))
                    r += 1
    lo_k = np.broadcast_to(np.asarray(pbar, dtype=float), (m + 1,))  # p̄ per fine step
    bounds: list[tuple[float | None, float | None]] = [
        (float(lo_k[k]), lim.max_pressure_bar) for k in range(m + 1) for _ in range(3)
    ]
    bounds += [(None, None)] * (2 * nxa) + [(0.0, None)]
    if schedule is not None:  # the lowest bellows sits at p̄ (ξ)
        starts = [k for _, k in schedule]
        for k in range(1, m + 1):
            low = schedule[int(np.searchsorted(starts, k, side="right")) - 1][0]
            bounds[3 * k + low] = (float(lo_k[k]), float(lo_k[k]))
    a_eq = sp.csr_matrix((eq_v, (eq_r, eq_c)), shape=(r, ns + 1))
    ub = _inequalities(levers, m, npv, nxa, ns, ref, w, limv, dt, sub, k0)
    if hold[2]:  # α monotone: sign·(θ_k − θ_{k+1}) ≤ 0 (θ_0 known)
        sgn = float(np.sign(ref["alpha"][-1] - ref["alpha"][0]))
        cols = npv + 3 * np.arange(m)
        d = sp.csr_matrix(
            (np.concatenate([np.full(m, -sgn), np.full(m - 1, sgn)]),
             (np.concatenate([np.arange(m), np.arange(1, m)]), np.concatenate([cols, cols[:-1]]))),
            shape=(m, ns + 1),
        )  # fmt: skip
        rhs = np.zeros(m)
        rhs[0] = -sgn * x0[0][0]
        ub = (sp.vstack([ub[0], d], format="csr"), np.concatenate([ub[1], rhs]))
    cost = np.zeros(ns + 1)
    cost[ns] = 1.0
    res = linprog(
        cost, A_ub=ub[0], b_ub=ub[1], A_eq=a_eq, b_eq=np.array(beq), bounds=bounds,
        method="highs-ipm",
    )  # fmt: skip
    if res.status != 0:
        return None
    z = np.asarray(res.x, dtype=float)
    ang: dict[str, Array] = {
        a: np.concatenate([[x0[i][0]], z[npv + i * nxa : npv + (i + 1) * nxa].reshape(m, 3)[:, 0]])[
            ::sub
        ]
        for i, a in enumerate(AXES)
    }
    err: dict[str, float] = {a: float(np.max(np.abs((ref[a] - ang[a])[k0:]))) for a in AXES}
    return Floor(float(z[ns]), err, z[:npv].reshape(m + 1, 3), ang, tuple(schedule or ()))


def _inequalities(
    levers: Array,
    m: int,
    npv: int,
    nxa: int,
    ns: int,
    ref: dict[str, Array],
    w: list[float],
    limv: tuple[ValveLimits, ValveRates | None],
    dt: float,
    sub: int,
    k0: int,
) -> tuple[sp.csr_matrix, Array]:
    """Rate, Δp and error rows (A_ub z ≤ b_ub)."""
    lim, valve = limv
    pad = sp.csr_matrix((3 * m, ns + 1 - npv))
    dp = sp.kron(sp.eye(m + 1), sp.csr_matrix(levers))
    blocks, rhs = [], []
    for d, sign in (("fill", 1.0), ("vent", -1.0)):
        # sign·(p_{k+1} − p_k) ≤ (r0 + r1 (p_k − p_ref)) dt  →  rows in (p_k, p_{k+1})
        if valve is None:
            r0 = np.full(3, lim.fill_rate_bar_s if d == "fill" else lim.vent_rate_bar_s)
            r1, ref_p = np.zeros(3), np.zeros(3)
        else:
            lines = valve.lines(d)
            r0 = np.array([ln.r0_bar_s for ln in lines])
            r1 = np.array([ln.r1_per_s for ln in lines])
            ref_p = np.array([ln.p_ref_bar for ln in lines])
        cur = np.tile(-sign - r1 * dt, m)
        rate = sp.diags([cur, np.full(3 * m, sign)], [0, 3], shape=(3 * m, npv))
        blocks.append(sp.hstack([rate, pad]))
        rhs.append(np.tile((r0 - r1 * ref_p) * dt, m))
    if lim.dp_limit_bar is not None:  # the user's cap; without it the bellows bounds limit Δp
        dpb = sp.hstack([dp, sp.csr_matrix((2 * (m + 1), ns + 1 - npv))])
        blocks += [dpb, -dpb]
        rhs += [np.full(2 * (m + 1), lim.dp_limit_bar)] * 2
    n = ref["alpha"].size - 1
    for i, a in enumerate(AXES):  # ±(SP_k − θ(t_k)) ≤ w s at the weighted samples
        ks = np.arange(max(k0, 1), n + 1)
        cols = npv + i * nxa + 3 * (ks * sub - 1)
        sel = sp.csr_matrix((np.ones(ks.size), (np.arange(ks.size), cols)), shape=(ks.size, ns + 1))
        s_col = sp.csr_matrix((np.full(ks.size, -w[i]), (np.arange(ks.size), np.full(ks.size, ns))),
                              shape=(ks.size, ns + 1))  # fmt: skip
        blocks += [sel + s_col, -sel + s_col]
        rhs += [ref[a][ks], -ref[a][ks]]
    return sp.vstack(blocks, format="csr"), np.concatenate(rhs)


def shaped_reference(
    model: LPVModel,
    reference_rad: dict[str, Array],
    pbar_bar: float,
    limits: ValveLimits,
    *,
    rest_from: int,
    rest_until: int,
    sample_dt_s: float,
    weighted_from: int = 0,
    substeps: int = 4,
    mass_kg: float = 0.0,
    geometry: BellowsGeometry | None = None,
    gravity_dir: Sequence[float] = (-1.0, 0.0, 0.0),
    beta_weight: float = 0.01,
) -> tuple[dict[str, Array], Floor]:
    r"""A reference the stack's allocation can follow within ``limits``: the model's angles of
    the ξ-floor (:func:`tracking_floor`, ``allocation="delta"``) of ``reference_rad`` with the
    arm at rest at the start pose up to sample ``rest_until``, at the end pose from sample
    ``rest_from`` on, and α moving monotonically in between.

    α is the angle the model reaches while staying as close (max norm) to the planned α as
    the valves allow; β is kept as planned, within ``beta_weight`` times α's deviation
    (w_β = beta_weight·w_α), so the shaped α costs β nothing. The move keeps its start and end
    poses and its times. Returns (reference [rad] per axis, the floor).
    """
    if not (math.isfinite(beta_weight) and 0 < beta_weight <= 1):
        raise ValueError(f"beta_weight must be in (0, 1], got {beta_weight!r}")
    f = tracking_floor(
        model, reference_rad, pbar_bar, limits, weights_rad=(1.0, beta_weight),
        sample_dt_s=sample_dt_s, substeps=substeps, weighted_from=weighted_from,
        mass_kg=mass_kg, geometry=geometry, gravity_dir=gravity_dir, allocation="delta",
        rest_from=rest_from, rest_until=rest_until, monotone=True,
    )  # fmt: skip
    out = {"alpha": f.angle_rad["alpha"].copy(), "beta": np.asarray(reference_rad["beta"], float)}
    out["alpha"][:weighted_from] = np.asarray(reference_rad["alpha"], float)[:weighted_from]
    return out, f
