"""The batch twin's 1 kHz tick across SIMD lanes: sensors, valve board, noise (compiled).

The per-tick steps 1–3 of :mod:`softarm.twin.core` for the :data:`~softarm.twin.lanes.L` arms of
a chunk, each a branch-free loop over lanes (the three channels unrolled inside it, so every
offset into the work array is a compile-time constant): every random draw of a lane is made
and then kept or dropped with that lane's switch (its xorshift64* state, kept as bits in the
row ``R_RNG``, advances only where the scalar kernel draws), faults and the board's trip are
masks, the PID step is :func:`~softarm.control.pressure_pid.pid_step` with its branches as
selects. The arithmetic is the scalar kernel's, operation for operation.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from softarm.control.pressure_pid import (
    G_EX,
    KD,
    KI,
    KP,
    P_CEIL,
    S_DFILT,
    S_INIT,
    S_INT,
    S_PREV,
    T_LEAD,
    TAU_D,
    U_MAX,
    H,
)
from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin import vmath as vm
from softarm.twin.lanes import (
    R_CAP,
    R_D,
    R_LINE,
    R_P,
    R_PID,
    R_PM,
    R_RNG,
    R_SAT,
    R_SP,
    R_SPC,
    R_SPD,
    R_U,
    R_USUM,
    R_X,
    L,
)
from softarm.twin.packing import BAR

F64 = NDArray[np.float64]
G9 = tuple[float, float, float, float, float, float, float, float, float]
S4 = tuple[float, float, float, float]
_MUL = np.uint64(2685821657736338717)
_TWO_PI = 2.0 * math.pi


@nb.njit(cache=True, error_model="numpy", inline="always")
def _u01(s: np.uint64) -> tuple[np.uint64, float]:
    """One xorshift64* draw: the new state and the uniform (0, 1) of
    :func:`~softarm.twin.core.rand_u01`."""
    s ^= s >> np.uint64(12)
    s ^= s << np.uint64(25)
    s ^= s >> np.uint64(27)
    v = (s * _MUL) >> np.uint64(11)
    return s, (float(v) + 0.5) / 9007199254740992.0


@nb.njit(cache=True, error_model="numpy", inline="always")
def _normal(s: np.uint64) -> tuple[np.uint64, float]:
    """:func:`~softarm.twin.core.rand_normal` on a state value: (new state, normal)."""
    s, u1 = _u01(s)
    s, u2 = _u01(s)
    return s, math.sqrt(-2.0 * vm.log(u1)) * vm.cos(_TWO_PI * u2)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _sense(g: float, st: np.uint64, noise: bool, sq: float, sigma: float, fault: bool,
           last: float) -> tuple[np.uint64, float, float]:  # fmt: skip
    """One chamber's sample from its gauge pressure ``g`` [Pa]: (generator state after it,
    sample [bar], 1 if it was non-finite and replaced by ``last`` else 0)."""
    s1, nrm = _normal(st)
    gq = sq * math.floor((g + sigma * nrm) / sq + 0.5)
    pm = (gq if noise else g) / BAR
    pm = np.nan if fault else pm
    bad = not math.isfinite(pm)
    return (s1 if noise else st), (last if bad else pm), (1.0 if bad else 0.0)


@nb.njit(cache=True, error_model="numpy")
def sensors(w: F64, tick: int) -> None:
    """Step 1: sample the chambers (noise, quantisation, injected NaN, rejection, trip); the
    three chambers written out, so that every offset is a constant."""
    for i in range(L):
        q = R_P * L + i
        noise, sq, sigma = w[q + P.E_SNOISE * L] > 0.0, w[q + P.SENS_Q * L], w[q + P.SENS_NOISE * L]
        patm, ch_nan = w[q + P.PATM * L], w[q + P.PNAN_CH * L]
        on = (w[q + P.PNAN_T0 * L] <= tick) & (tick < w[q + P.PNAN_T1 * L])
        o0, o1, o2 = R_PID * L + i, (R_PID + 4) * L + i, (R_PID + 8) * L + i
        last0 = w[o0 + S_PREV * L] if w[o0 + S_INIT * L] > 0.0 else 0.0
        last1 = w[o1 + S_PREV * L] if w[o1 + S_INIT * L] > 0.0 else 0.0
        last2 = w[o2 + S_PREV * L] if w[o2 + S_INIT * L] > 0.0 else 0.0
        g0 = w[(R_X + Ly.X_P) * L + i] - patm
        g1 = w[(R_X + Ly.X_P + 1) * L + i] - patm
        g2 = w[(R_X + Ly.X_P + 2) * L + i] - patm
        st = vm.f2u(w[R_RNG * L + i])
        st, pm0, b0 = _sense(g0, st, noise, sq, sigma, on & (ch_nan == 0.0), last0)
        st, pm1, b1 = _sense(g1, st, noise, sq, sigma, on & (ch_nan == 1.0), last1)
        st, pm2, b2 = _sense(g2, st, noise, sq, sigma, on & (ch_nan == 2.0), last2)
        w[R_RNG * L + i] = vm.u2f(st)
        w[R_PM * L + i], w[(R_PM + 1) * L + i], w[(R_PM + 2) * L + i] = pm0, pm1, pm2
        rej = (R_D + Ly.D_REJECTED) * L + i
        w[rej] = ((w[rej] + b0) + b1) + b2
        high = max(pm0, max(pm1, pm2)) * BAR > w[q + P.PTRIP * L]
        trip = (R_D + Ly.D_TRIPPED) * L + i
        w[trip] = 1.0 if high else w[trip]


@nb.njit(cache=True, error_model="numpy")
def delay_line(w: F64, tick: int, n_line: int) -> None:
    """The transport delay line: write the step's setpoints at row ``tick mod (D + 1)``, read
    the row written D ticks ago into ``R_SPD`` (the setpoints themselves for D = 0)."""
    wr, rd = R_LINE + 3 * (tick % n_line), R_LINE + 3 * ((tick + 1) % n_line)
    for ch in range(3):
        for i in range(L):
            sp = w[(R_SP + ch) * L + i]
            if n_line > 1:
                w[(wr + ch) * L + i] = sp
                sp = w[(rd + ch) * L + i]
            w[(R_SPD + ch) * L + i] = sp


@nb.njit(cache=True, error_model="numpy", inline="always")
def _pid(g: G9, sp: float, meas: float, st: S4, run: bool, stuck: bool,
         u_stuck: float) -> tuple[float, float, float, float, float]:  # fmt: skip
    """:func:`~softarm.control.pressure_pid.pid_step` as selects, from the loop's state
    ``st`` = (integrator, filtered rate, previous sample, started): (u, the new state); the
    state is kept where the board has tripped (``run`` false, u = −1), ``stuck`` overrides u;
    ``g`` the gains (h, u_max, K_p, K_i, K_d, τ_d, g_ex, p_c, t_c)."""
    h, u_max, kp, ki, kd, tau_d, g_ex, p_c, t_c = g
    i_old, df_old, p_old, init = st
    fresh = init == 0.0
    prev = meas if fresh else p_old
    dfilt = 0.0 if fresh else df_old
    dfilt += h / (tau_d + h) * ((meas - prev) / h - dfilt)
    e = sp - meas
    v = kp * e + i_old - kd * dfilt
    v = v * g_ex if v < 0.0 else v
    u = min(max(v, -u_max), u_max)
    windup = ((v > u_max) & (e > 0.0)) | ((v < -u_max) & (e < 0.0))
    over = meas + t_c * dfilt - p_c
    cut = over >= 0.0
    u = min(u, max(-g_ex * kp * over, -u_max)) if cut else u
    windup = windup | (cut & (e > 0.0))
    i_new = min(max(i_old + ki * h * e, -u_max), u_max)
    u = u_stuck if stuck else u
    return (
        u if run else -1.0,
        i_new if (run & (not windup)) else i_old,
        dfilt if run else df_old,
        meas if run else p_old,
        1.0 if run else init,
    )


@nb.njit(cache=True, error_model="numpy")
def valve_board(w: F64, gains: F64, tick: int) -> None:
    """Step 2 after :func:`delay_line`: clamp to [0, p_max], trip to vent, the PID loops (the
    three channels written out, so that every offset is a constant)."""
    u_max = gains[U_MAX]
    g = (
        gains[H],
        u_max,
        gains[KP],
        gains[KI],
        gains[KD],
        gains[TAU_D],
        gains[G_EX],
        gains[P_CEIL],
        gains[T_LEAD],
    )
    for i in range(L):
        q = R_P * L + i
        run = w[(R_D + Ly.D_TRIPPED) * L + i] <= 0.0
        sat_ch, u_stuck = w[q + P.SAT_CH * L], w[q + P.SAT_U * L]
        sat_on = (w[q + P.SAT_T0 * L] <= tick) & (tick < w[q + P.SAT_T1 * L])
        top = w[q + P.PMAX * L] / BAR
        o0, o1, o2 = R_PID * L + i, (R_PID + 4) * L + i, (R_PID + 8) * L + i
        sp0 = _clamp(w[R_SPD * L + i], top)
        sp1 = _clamp(w[(R_SPD + 1) * L + i], top)
        sp2 = _clamp(w[(R_SPD + 2) * L + i], top)
        m0, m1, m2 = w[R_PM * L + i], w[(R_PM + 1) * L + i], w[(R_PM + 2) * L + i]
        t0 = (w[o0 + S_INT * L], w[o0 + S_DFILT * L], w[o0 + S_PREV * L], w[o0 + S_INIT * L])
        t1 = (w[o1 + S_INT * L], w[o1 + S_DFILT * L], w[o1 + S_PREV * L], w[o1 + S_INIT * L])
        t2 = (w[o2 + S_INT * L], w[o2 + S_DFILT * L], w[o2 + S_PREV * L], w[o2 + S_INIT * L])
        u0, a0, b0, c0, d0 = _pid(g, sp0, m0, t0, run, sat_on & (sat_ch == 0.0), u_stuck)
        u1, a1, b1, c1, d1 = _pid(g, sp1, m1, t1, run, sat_on & (sat_ch == 1.0), u_stuck)
        u2, a2, b2, c2, d2 = _pid(g, sp2, m2, t2, run, sat_on & (sat_ch == 2.0), u_stuck)
        w[o0 + S_INT * L], w[o0 + S_DFILT * L], w[o0 + S_PREV * L], w[o0 + S_INIT * L] = (
            a0,
            b0,
            c0,
            d0,
        )
        w[o1 + S_INT * L], w[o1 + S_DFILT * L], w[o1 + S_PREV * L], w[o1 + S_INIT * L] = (
            a1,
            b1,
            c1,
            d1,
        )
        w[o2 + S_INT * L], w[o2 + S_DFILT * L], w[o2 + S_PREV * L], w[o2 + S_INIT * L] = (
            a2,
            b2,
            c2,
            d2,
        )
        w[R_SPC * L + i], w[(R_SPC + 1) * L + i], w[(R_SPC + 2) * L + i] = sp0, sp1, sp2
        w[R_U * L + i], w[(R_U + 1) * L + i], w[(R_U + 2) * L + i] = u0, u1, u2
        n = w[R_SAT * L + i] + (1.0 if abs(u0) >= u_max else 0.0)
        n += 1.0 if abs(u1) >= u_max else 0.0
        w[R_SAT * L + i] = n + (1.0 if abs(u2) >= u_max else 0.0)
        w[R_USUM * L + i] += u0
        w[(R_USUM + 1) * L + i] += u1
        w[(R_USUM + 2) * L + i] += u2
        pneu, patm = w[q + P.E_PNEU * L] != 0.0, w[q + P.PATM * L]
        x0, x1, x2 = (R_X + Ly.X_P) * L + i, (R_X + Ly.X_P + 1) * L + i, (R_X + Ly.X_P + 2) * L + i
        w[x0] = w[x0] if pneu else sp0 * BAR + patm
        w[x1] = w[x1] if pneu else sp1 * BAR + patm
        w[x2] = w[x2] if pneu else sp2 * BAR + patm


@nb.njit(cache=True, error_model="numpy", inline="always")
def _clamp(sp: float, top: float) -> float:
    """The board's setpoint: NaN vents (0), then clamped to [0, p_max] [bar]."""
    sp = 0.0 if not (sp == sp) else sp
    return min(max(sp, 0.0), top)


@nb.njit(cache=True, error_model="numpy")
def torque_noise(w: F64) -> None:
    """Step 3: the band-limited torque noise (two normals where its σ > 0)."""
    for i in range(L):
        aa = w[(R_P + P.TN_A) * L + i]
        bb = w[(R_P + P.TN_SIGMA) * L + i] * math.sqrt(1.0 - aa * aa)
        s0 = vm.f2u(w[R_RNG * L + i])
        s1, n1 = _normal(s0)
        s2, n2 = _normal(s1)
        on = bb > 0.0
        ta, tb = (R_D + Ly.D_TN_A) * L + i, (R_D + Ly.D_TN_B) * L + i
        w[ta] = aa * w[ta] + bb * n1 if on else w[ta]
        w[tb] = aa * w[tb] + bb * n2 if on else w[tb]
        w[R_RNG * L + i] = vm.u2f(s2 if on else s0)


@nb.njit(cache=True, error_model="numpy")
def frame_directions(w: F64) -> None:
    """Step 6's vector part (:func:`~softarm.twin.core.capture_frame`): the measured tip vector
    R n(α + φ_α, β + φ_β) plus marker noise into rows ``R_CAP`` … + 2 and the dropout draw into
    ``R_CAP + 3`` (1: dropped), each draw kept where the lane's switch is on."""
    for i in range(L):
        q = R_P * L + i
        ef = w[q + P.E_FLEX * L]
        a = w[(R_X + Ly.X_ALPHA) * L + i] + w[(R_X + Ly.X_PHI_A) * L + i] * ef
        b = w[(R_X + Ly.X_BETA) * L + i] + w[(R_X + Ly.X_PHI_B) * L + i] * ef
        rad = w[q + P.R0 * L] + w[(R_X + Ly.X_R) * L + i]
        sa, ca = vm.sincos(a)
        sb, cb = vm.sincos(b)
        s0 = vm.f2u(w[R_RNG * L + i])
        s1, n1 = _normal(s0)
        s2, n2 = _normal(s1)
        s3, n3 = _normal(s2)
        noise = w[q + P.E_MNOISE * L] > 0.0
        sig = w[q + P.MARKER_NOISE * L]
        nx, ny, nz = rad * sb, -rad * cb * sa, rad * cb * ca
        w[R_CAP * L + i] = nx + sig * n1 if noise else nx
        w[(R_CAP + 1) * L + i] = ny + sig * n2 if noise else ny
        w[(R_CAP + 2) * L + i] = nz + sig * n3 if noise else nz
        s3 = s3 if noise else s0
        s4, u = _u01(s3)
        drop_on = w[q + P.E_MDROP * L] > 0.0
        w[(R_CAP + 3) * L + i] = 1.0 if (drop_on & (u < w[q + P.DROP_P * L])) else 0.0
        w[R_RNG * L + i] = vm.u2f(s4 if drop_on else s3)
