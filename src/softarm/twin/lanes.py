r"""The batch twin's right-hand side and RK4 step across SIMD lanes (compiled).

A chunk of :data:`L` arms lives in one flat work array, field-major: entry ``f`` of arm
(lane) ``i`` at ``w[(row + f) * L + i]`` with the rows of :data:`ROWS` (a structure of arrays
with offsets known at compile time, so LLVM proves the lanes independent and vectorises each
loop over them). The loops over lanes are branch-free: every ``if`` of
:func:`~softarm.twin.mechanics.rhs` becomes a select of both sides (effects, joint limits,
valve direction, flow regime), and the sine and cosine come from :mod:`~softarm.twin.vmath`.
The arithmetic is the scalar kernel's, operation for operation; only the sine and cosine differ
from libm's (by at most one ulp), so each lane follows
:func:`~softarm.twin.integrator.rk4_step` on that arm to about 1e-15 relative
(``tests/test_twin_lanes.py`` checks 1e-9 over whole schedules).

What is rare and needs libm (the contact force on the tray, gravity in another orientation,
an injected leak) is computed per lane in a scalar pass before the vector loop, only when some
lane of the chunk needs it.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin import vmath as vm
from softarm.twin.mechanics import (
    C_FLOW,
    C_INV_1MB,
    C_INV_PT1,
    C_INV_PT2,
    C_INV_QLIM2,
    C_LAM_SLOPE,
    C_LEAK,
    NC,
    S3,
    contact_force,
    gravity_factors,
)
from softarm.twin.packing import R_AIR
from softarm.twin.pneumatics import mass_flow_k

F64 = NDArray[np.float64]

#: Lanes per chunk: two AVX2 / one AVX-512 vector of float64 per operation and field.
L = 8
_NX = Ly.NX
R_X, R_TMP = 0, _NX  # the state and the stage's trial state
R_K4, R_ACC = 2 * _NX, 3 * _NX  # the stage's derivative (the last stage's at the end), the sum
R_P = 4 * _NX  # packed parameters (P.NP rows)
R_C = R_P + P.NP  # derived constants (NC rows)
R_PHI = R_C + NC  # spool propagators Φ(h/2), Φ(h) (8 rows)
R_VD = R_PHI + 8  # e^{-h/τ} of the four vacuum time constants (4 rows)
R_D = R_VD + 4  # discrete state (Ly.ND rows)
R_PID = R_D + Ly.ND  # the three PID loops' states (12 rows, loop-major)
R_SP = R_PID + 12  # the step's setpoints [bar] (3 rows)
R_SPC, R_U, R_PM, R_USUM = R_SP + 3, R_SP + 6, R_SP + 9, R_SP + 12  # 3 rows each
R_SAT, R_LOAD, R_PSUP, R_VT, R_DEC = R_SP + 15, R_SP + 16, R_SP + 17, R_SP + 18, R_SP + 19
R_CONT, R_GAX, R_GA, R_GB, R_LEAK = R_SP + 20, R_SP + 21, R_SP + 22, R_SP + 23, R_SP + 24
R_RNG, R_SPD = R_SP + 25, R_SP + 26  # xorshift64* states (bits), delayed setpoints (3 rows)
R_CAP = R_SP + 29  # a motion-capture frame's tip vector and dropout (4 rows)
R_LINE = R_SP + 33  # the transport delay lines ((D + 1) × 3 rows) follow
ROWS = R_LINE


@nb.njit(cache=True, error_model="numpy", inline="always")
def _joint(th: float, dth: float, k: float, c3: float, damp: float, qlim: float, klim: float,
           clim: float, lim_on: bool, inv_q2: float) -> float:  # fmt: skip
    """:func:`~softarm.twin.mechanics.joint_torque` (``c3``, ``damp`` with their switches),
    the limit spring as a select."""
    cubic = 1.0 + c3 * (th * th * inv_q2)
    tau = -k * cubic * th - damp * dth
    excess = abs(th) - qlim
    s = 1.0 if th > 0.0 else -1.0
    lim = tau - (s * klim * excess + clim * dth)
    return lim if (lim_on & (excess > 0.0)) else tau


@nb.njit(cache=True, error_model="numpy", inline="always")
def _flow(c: float, p1: float, p2: float, b: float, ib: float, xl: float, ls: float) -> float:
    """:func:`~softarm.twin.pneumatics.mass_flow_k`, its branches as selects."""
    fwd = p1 >= p2
    pu = p1 if fwd else p2
    x = (p2 if fwd else p1) / pu
    r = (x - b) * ib
    sub = math.sqrt(max(0.0, 1.0 - r * r))
    phi = 1.0 if x <= b else (sub if x < xl else ls * max(0.0, 1.0 - x))
    m = c * pu * phi
    m = m if fwd else -m
    return m if c > 0.0 else 0.0


@nb.njit(cache=True, error_model="numpy")
def rhs_lanes(w: F64) -> None:
    """Mechanical part of the derivative of the trial state (rows ``R_TMP``) into rows ``R_K4``
    for every lane (chambers: :func:`chambers_lanes`; spools and vacuum left out, advanced
    exactly by :func:`rk4_lanes`); inputs in the rows ``R_U`` … ``R_LEAK``."""
    s, dst = R_TMP, R_K4
    for i in range(L):
        a, b = w[(s + Ly.X_ALPHA) * L + i], w[(s + Ly.X_BETA) * L + i]
        da, db = w[(s + Ly.X_DALPHA) * L + i], w[(s + Ly.X_DBETA) * L + i]
        r = w[(s + Ly.X_R) * L + i]
        axial = w[(R_P + P.E_AXIAL) * L + i] > 0.0
        dr = w[(s + Ly.X_DR) * L + i] if axial else 0.0
        load = w[R_LOAD * L + i]
        big_m = w[(R_P + P.M) * L + i]
        rad = w[(R_P + P.R0) * L + i] + r
        jc_coef = load + big_m / 4.0
        mu = w[(R_P + P.FLEX_MU) * L + i] * w[(R_P + P.E_FLEX) * L + i]
        jf_coef = mu * big_m / 4.0
        jr = (jc_coef - jf_coef) * rad * rad
        jf = jf_coef * rad * rad
        djr = 2.0 * (jc_coef - jf_coef) * rad * dr
        grav = (big_m / 2.0 + load) * w[(R_P + P.G) * L + i] * w[(R_P + P.E_GRAV) * L + i]
        sb, cb = vm.sincos(b)
        patm = w[(R_P + P.PATM) * L + i]
        pg_a = w[(s + Ly.X_P) * L + i] - patm
        pg_b = w[(s + Ly.X_P + 1) * L + i] - patm
        pg_c = w[(s + Ly.X_P + 2) * L + i] - patm
        p_mean = (pg_a + pg_b + pg_c) / 3.0
        kp_on = w[(R_P + P.E_KP) * L + i] > 0.0
        k = w[(R_P + P.KM) * L + i] + w[(R_P + P.KAPPA) * L + i] * (
            p_mean if kp_on else w[(R_P + P.AX_PREF) * L + i]
        )
        inv_q2 = w[(R_C + C_INV_QLIM2) * L + i]
        q2 = (a * a + b * b) * inv_q2
        shrink = w[(R_P + P.ETA_SHRINK) * L + i] * w[(R_P + P.E_SHRINK) * L + i] * q2
        eta = w[(R_P + P.ETA) * L + i] * w[(R_P + P.ETA_FACTOR) * L + i] * (1.0 - shrink)
        c3 = w[(R_P + P.C3) * L + i] * w[(R_P + P.E_CUBIC) * L + i]
        damp = w[(R_P + P.DAMP) * L + i] * w[(R_P + P.E_DAMP) * L + i]
        qlim, klim = w[(R_P + P.QLIM) * L + i], w[(R_P + P.KLIM) * L + i]
        clim, lim_on = w[(R_P + P.CLIM) * L + i], w[(R_P + P.E_LIM) * L + i] > 0.0
        jt_a = _joint(a, da, k, c3, damp, qlim, klim, clim, lim_on, inv_q2)
        jt_b = _joint(b, db, k, c3, damp, qlim, klim, clim, lim_on, inv_q2)
        la, lb = R_P + P.LEV_A, R_P + P.LEV_B
        tq_a = w[la * L + i] * pg_a + w[(la + 1) * L + i] * pg_b + w[(la + 2) * L + i] * pg_c
        tq_b = w[lb * L + i] * pg_a + w[(lb + 1) * L + i] * pg_b + w[(lb + 2) * L + i] * pg_c
        paper = w[(R_P + P.BELLOWS_PAPER) * L + i] > 0.0
        tn_a, tn_b = w[(R_D + Ly.D_TN_A) * L + i], w[(R_D + Ly.D_TN_B) * L + i]
        tau_a = (eta * S3 * (pg_b - pg_c) if paper else eta * tq_a) + jt_a + tn_a
        tau_b = (eta * (-pg_a + 0.5 * (pg_b + pg_c)) if paper else eta * tq_b) + jt_b + tn_b
        ve = w[(R_P + P.E_VE) * L + i]
        za1, za2 = w[(s + Ly.X_ZA) * L + i], w[(s + Ly.X_ZA + 1) * L + i]
        zb1, zb2 = w[(s + Ly.X_ZB) * L + i], w[(s + Ly.X_ZB + 1) * L + i]
        tau_a -= ve * (za1 + za2)
        tau_b -= ve * (zb1 + zb2)
        i1, i2 = w[(R_C + C_INV_PT1) * L + i], w[(R_C + C_INV_PT2) * L + i]
        pk1, pk2 = w[(R_P + P.PK1) * L + i], w[(R_P + P.PK2) * L + i]
        w[(dst + Ly.X_ZA) * L + i] = ve * (pk1 * da - za1 * i1)
        w[(dst + Ly.X_ZA + 1) * L + i] = ve * (pk2 * da - za2 * i2)
        w[(dst + Ly.X_ZB) * L + i] = ve * (pk1 * db - zb1 * i1)
        w[(dst + Ly.X_ZB + 1) * L + i] = ve * (pk2 * db - zb2 * i2)
        phi_a, phi_b = w[(s + Ly.X_PHI_A) * L + i], w[(s + Ly.X_PHI_B) * L + i]
        dphi_a, dphi_b = w[(s + Ly.X_DPHI_A) * L + i], w[(s + Ly.X_DPHI_B) * L + i]
        fk, fc = w[(R_P + P.FLEX_K) * L + i], w[(R_P + P.FLEX_C) * L + i]
        f_a = fk * phi_a + fc * dphi_a
        f_b = fk * phi_b + fc * dphi_b
        flex = mu > 0.0
        tau_a = tau_a + f_a if flex else tau_a
        tau_b = tau_b + f_b if flex else tau_b
        upright = w[(R_P + P.GRAV_UPRIGHT) * L + i] > 0.0
        g_ax = -sb if upright else w[R_GAX * L + i]
        tau_a = tau_a if upright else tau_a + grav * rad * w[R_GA * L + i]
        tau_b = tau_b if upright else tau_b + grav * rad * w[R_GB * L + i]
        dda = (tau_a - djr * cb * cb * da + 2.0 * jr * sb * cb * da * db) / (jr * cb * cb)
        num_b = tau_b - djr * db - jr * sb * cb * da * da
        ddb = (num_b - grav * rad * cb if upright else num_b) / jr
        w[(dst + Ly.X_ALPHA) * L + i] = da
        w[(dst + Ly.X_BETA) * L + i] = db
        w[(dst + Ly.X_DALPHA) * L + i] = dda
        w[(dst + Ly.X_DBETA) * L + i] = ddb
        inv_jf = 1.0 / jf
        w[(dst + Ly.X_PHI_A) * L + i] = dphi_a if flex else 0.0
        w[(dst + Ly.X_PHI_B) * L + i] = dphi_b if flex else 0.0
        w[(dst + Ly.X_DPHI_A) * L + i] = -dda - f_a * inv_jf if flex else 0.0
        w[(dst + Ly.X_DPHI_B) * L + i] = -ddb - f_b * inv_jf if flex else 0.0
        p_low = min(pg_a, min(pg_b, pg_c))
        r_rest = w[(R_P + P.AX_GAIN) * L + i] * (p_low - w[(R_P + P.AX_PREF) * L + i])
        ddr = (
            jc_coef * rad * (db * db + cb * cb * da * da)
            + grav * g_ax
            - w[(R_P + P.AX_K) * L + i] * (r - r_rest)
            - w[(R_P + P.AX_C) * L + i] * dr
            - w[R_CONT * L + i]
        ) / (big_m + load)
        w[(dst + Ly.X_R) * L + i] = dr if axial else 0.0
        w[(dst + Ly.X_DR) * L + i] = ddr if axial else 0.0


@nb.njit(cache=True, error_model="numpy")
def chambers_lanes(w: F64) -> None:
    """dp/dt of the three chambers of every lane (valve flow, leak, volume change)."""
    for i in range(L):
        s, dst = R_TMP, R_K4
        a, b = w[(s + Ly.X_ALPHA) * L + i], w[(s + Ly.X_BETA) * L + i]
        da, db = w[(s + Ly.X_DALPHA) * L + i], w[(s + Ly.X_DBETA) * L + i]
        r = w[(s + Ly.X_R) * L + i]
        dr = w[(s + Ly.X_DR) * L + i] if w[(R_P + P.E_AXIAL) * L + i] > 0.0 else 0.0
        pneu = w[(R_P + P.E_PNEU) * L + i] > 0.0
        vol_on = w[(R_P + P.E_VOL) * L + i] > 0.0
        eta, a_ax = w[(R_P + P.ETA) * L + i], w[(R_P + P.A_AX) * L + i]
        v0, patm = w[(R_P + P.V0) * L + i], w[(R_P + P.PATM) * L + i]
        bc, xl = w[(R_P + P.BCRIT) * L + i], w[(R_P + P.PR_LAM) * L + i]
        ib, ls = w[(R_C + C_INV_1MB) * L + i], w[(R_C + C_LAM_SLOPE) * L + i]
        cf, sdb = w[(R_C + C_FLOW) * L + i], w[(R_P + P.SP_DB) * L + i]
        p_sup = w[R_PSUP * L + i]
        rt = R_AIR * w[(R_P + P.TEMP) * L + i]
        k_in, k_out = w[(R_P + P.K_IN) * L + i], w[(R_P + P.K_OUT) * L + i]
        k_vol = w[(R_P + P.K_VOL) * L + i]
        for ch in range(3):
            ca_i, cb_i = w[(R_P + P.LEV_A + ch) * L + i], w[(R_P + P.LEV_B + ch) * L + i]
            vol = v0 + eta * (ca_i * a + cb_i * b) + a_ax * r if vol_on else v0
            dvol = eta * (ca_i * da + cb_i * db) + a_ax * dr if vol_on else 0.0
            x = w[(s + Ly.X_SPOOL + ch) * L + i]
            ax = abs(x)
            o = (ax - sdb) / (1.0 - sdb)
            o = 0.0 if ax <= sdb else (o if x > 0.0 else -o)
            pi = w[(s + Ly.X_P + ch) * L + i]
            fill = o > 0.0
            m = _flow(abs(o) * cf, p_sup if fill else pi, pi if fill else patm, bc, ib, xl, ls)
            m_in = m if fill else 0.0
            m_out = m if o < 0.0 else 0.0
            if_leak = w[(R_P + P.LEAK_CH) * L + i] == ch
            m_out = m_out + w[R_LEAK * L + i] if if_leak else m_out
            net = 0.0 + (k_in * m_in if m_in >= 0.0 else k_out * m_in)
            net -= k_out * m_out if m_out >= 0.0 else k_in * m_out
            rate = (rt * net - k_vol * pi * dvol) / vol
            w[(dst + Ly.X_P + ch) * L + i] = rate if pneu else 0.0


@nb.njit(cache=True, error_model="numpy")
def rare_terms(w: F64, p: F64, lanes: NDArray[np.int64], on_tray: bool) -> None:
    """The scalar pass before :func:`rhs_lanes`: contact force, gravity factors of another
    orientation and the injected leak's flow of each lane that needs them (libm, as the scalar
    kernel); ``p`` the arms' packed parameters, ``lanes`` the arm of each lane."""
    s = R_TMP
    for i in range(L):
        q = p[lanes[i]]
        a, b = w[(s + Ly.X_ALPHA) * L + i], w[(s + Ly.X_BETA) * L + i]
        rad = q[P.R0] + w[(s + Ly.X_R) * L + i]
        tray = on_tray and w[(R_D + Ly.D_ON_TRAY) * L + i] > 0.0 and q[P.E_AXIAL] > 0.0
        w[R_CONT * L + i] = contact_force(a, b, rad, q) if tray else 0.0
        if q[P.GRAV_UPRIGHT] == 0.0:
            w[R_GAX * L + i], w[R_GA * L + i], w[R_GB * L + i] = gravity_factors(a, b, q)
        ch = int(q[P.LEAK_CH])
        if 0 <= ch < 3:
            pi = w[(s + Ly.X_P + ch) * L + i]
            c = w[(R_C + C_LEAK) * L + i]
            ib, ls = w[(R_C + C_INV_1MB) * L + i], w[(R_C + C_LAM_SLOPE) * L + i]
            w[R_LEAK * L + i] = mass_flow_k(c, pi, q[P.PATM], q[P.BCRIT], ib, q[P.PR_LAM], ls)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _stage_field(w: F64, f: int, c: float, wk: float, first: bool) -> None:
    """Field ``f`` of every lane after a stage (see :func:`_stage`)."""
    for i in range(L):
        k = w[(R_K4 + f) * L + i]
        acc = w[(R_ACC + f) * L + i]
        w[(R_ACC + f) * L + i] = k if first else acc + wk * k
        w[(R_TMP + f) * L + i] = w[(R_X + f) * L + i] + c * k


@nb.njit(cache=True, error_model="numpy")
def _stage(w: F64, c: float, wk: float, first: bool, o: int) -> None:
    """After a stage: the sum R_ACC (+)= wk k, the next trial state x + c k, spools exact
    after the propagator rows ``R_PHI + o`` (u held)."""
    for f in range(Ly.X_SPOOL):
        _stage_field(w, f, c, wk, first)
    for f in range(Ly.X_ZA, Ly.X_PVAC):
        _stage_field(w, f, c, wk, first)
    if o == 0:
        _spools(w, 0)
    else:
        _spools(w, 4)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _prop(
    u: float, s: float, ds: float, ph: tuple[float, float, float, float]
) -> tuple[float, float]:
    """A spool's position and rate after the propagator ``ph`` from (s, ds) with u held."""
    e = s - u
    return u + ph[0] * e + ph[1] * ds, ph[2] * e + ph[3] * ds


@nb.njit(cache=True, error_model="numpy", inline="always")
def _spools(w: F64, o: int) -> None:
    """Trial spools of every lane after the propagator rows ``R_PHI + o`` (the three spools
    written out, so that every offset is a constant)."""
    for i in range(L):
        ph = (w[(R_PHI + o) * L + i], w[(R_PHI + o + 1) * L + i],
              w[(R_PHI + o + 2) * L + i], w[(R_PHI + o + 3) * L + i])  # fmt: skip
        xs, xd = R_X + Ly.X_SPOOL, R_X + Ly.X_DSPOOL
        ts, td = R_TMP + Ly.X_SPOOL, R_TMP + Ly.X_DSPOOL
        w[ts * L + i], w[td * L + i] = _prop(w[R_U * L + i], w[xs * L + i], w[xd * L + i], ph)
        w[(ts + 1) * L + i], w[(td + 1) * L + i] = _prop(
            w[(R_U + 1) * L + i], w[(xs + 1) * L + i], w[(xd + 1) * L + i], ph
        )
        w[(ts + 2) * L + i], w[(td + 2) * L + i] = _prop(
            w[(R_U + 2) * L + i], w[(xs + 2) * L + i], w[(xd + 2) * L + i], ph
        )


@nb.njit(cache=True, error_model="numpy")
def _finish(w: F64, c6: float) -> None:
    """x += h/6 (k1 + 2 k2 + 2 k3 + k4); spools exact (clamped at the stops), vacuum exact."""
    for f in range(Ly.X_SPOOL):
        for i in range(L):
            w[(R_X + f) * L + i] += c6 * (w[(R_ACC + f) * L + i] + w[(R_K4 + f) * L + i])
    for f in range(Ly.X_ZA, Ly.X_PVAC):
        for i in range(L):
            w[(R_X + f) * L + i] += c6 * (w[(R_ACC + f) * L + i] + w[(R_K4 + f) * L + i])
    for i in range(L):
        for ch in range(3):
            sp = w[(R_TMP + Ly.X_SPOOL + ch) * L + i]
            dsp = w[(R_TMP + Ly.X_DSPOOL + ch) * L + i]
            out = (sp > 1.0) | (sp < -1.0)
            w[(R_X + Ly.X_SPOOL + ch) * L + i] = (1.0 if sp > 0.0 else -1.0) if out else sp
            w[(R_X + Ly.X_DSPOOL + ch) * L + i] = 0.0 if out else dsp
        vt = w[R_VT * L + i]
        pv0 = w[(R_X + Ly.X_PVAC) * L + i]
        w[(R_X + Ly.X_PVAC) * L + i] = vt + (pv0 - vt) * w[R_DEC * L + i]


@nb.njit(cache=True, error_model="numpy")
def _eval(w: F64, p: F64, lanes: NDArray[np.int64], rare: bool, tray: bool) -> None:
    """One evaluation of the right-hand side at the trial state (rows R_TMP into R_K4)."""
    if rare:
        rare_terms(w, p, lanes, tray)
    rhs_lanes(w)
    chambers_lanes(w)


@nb.njit(cache=True, error_model="numpy")
def rk4_lanes(w: F64, h: float, p: F64, lanes: NDArray[np.int64], rare: bool, tray: bool) -> None:
    """:func:`~softarm.twin.integrator.rk4_step` of every lane, in place (``R_K4`` keeps the
    derivative at the end of the step); ``rare`` runs :func:`rare_terms` before each stage."""
    for f in range(Ly.NX):
        for i in range(L):
            w[(R_TMP + f) * L + i] = w[(R_X + f) * L + i]
    _eval(w, p, lanes, rare, tray)
    _stage(w, 0.5 * h, 1.0, True, 0)
    _eval(w, p, lanes, rare, tray)
    _stage(w, 0.5 * h, 2.0, False, 0)
    _eval(w, p, lanes, rare, tray)
    _stage(w, h, 2.0, False, 4)
    _eval(w, p, lanes, rare, tray)
    _finish(w, h / 6.0)
