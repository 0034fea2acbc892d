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

from softarm.control.pressure_pid import G_EX, KD, KI, KP, S_DFILT, S_INIT, S_INT, S_PREV, TAU_D
from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin import vmath as vm
from softarm.twin.lanes import (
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


@nb.njit(cache=True, error_model="numpy")
def valve_board(w: F64, gains: F64, tick: int) -> None:
    """Step 2 after :func:`delay_line`: clamp to [0, p_max], trip to vent, the PID loops."""
    h, u_max = gains[5], gains[4]
    kp, ki, kd, g_ex, fil = gains[KP], gains[KI], gains[KD], gains[G_EX], h / (gains[TAU_D] + h)
    for i in range(L):
        for ch in range(3):
            sp = w[(R_SPD + ch) * L + i]
            sp = 0.0 if not (sp == sp) else sp
            q = R_P * L + i
            spc = min(max(sp, 0.0), w[q + P.PMAX * L] / BAR)
            w[(R_SPC + ch) * L + i] = spc
            meas = w[(R_PM + ch) * L + i]
            o = (R_PID + 4 * ch) * L + i
            fresh = w[o + S_INIT * L] == 0.0
            prev = meas if fresh else w[o + S_PREV * L]
            dfilt = 0.0 if fresh else w[o + S_DFILT * L]
            dfilt += fil * ((meas - prev) / h - dfilt)
            e = spc - meas
            i_old = w[o + S_INT * L]
            v = kp * e + i_old - kd * dfilt
            v = v * g_ex if v < 0.0 else v
            u = min(max(v, -u_max), u_max)
            windup = ((v > u_max) & (e > 0.0)) | ((v < -u_max) & (e < 0.0))
            i_new = min(max(i_old + ki * h * e, -u_max), u_max)
            run = w[(R_D + Ly.D_TRIPPED) * L + i] <= 0.0
            if_sat = (w[q + P.SAT_CH * L] == ch) & (w[q + P.SAT_T0 * L] <= tick)
            u = w[q + P.SAT_U * L] if (if_sat & (tick < w[q + P.SAT_T1 * L])) else u
            u = u if run else -1.0
            w[o + S_PREV * L] = meas if run else w[o + S_PREV * L]
            w[o + S_DFILT * L] = dfilt if run else w[o + S_DFILT * L]
            w[o + S_INIT * L] = 1.0 if run else w[o + S_INIT * L]
            w[o + S_INT * L] = i_new if (run & (not windup)) else i_old
            w[(R_U + ch) * L + i] = u
            w[R_SAT * L + i] += 1.0 if abs(u) >= u_max else 0.0
            w[(R_USUM + ch) * L + i] += u
            xp = (R_X + Ly.X_P + ch) * L + i
            pneu = w[q + P.E_PNEU * L] != 0.0
            w[xp] = w[xp] if pneu else spc * BAR + w[q + P.PATM * L]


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
