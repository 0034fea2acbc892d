"""The batch twin's open-loop schedule on SIMD lanes (compiled, parallel over chunks of arms).

:func:`advance_lanes_schedule` is :func:`~softarm.twin.core.advance_batch_schedule` with the
arms laid across lanes: each chunk of :data:`~softarm.twin.lanes.L` arms is gathered into one
field-major work array, runs every step and tick through the lane loops of
:mod:`~softarm.twin.lanes_tick` and :mod:`~softarm.twin.lanes`, and is scattered back. The
discrete, rare parts stay scalar per arm and call the scalar kernel's own functions: the
gripper's checks (only for an arm with an object on the tray or in the cup), the
motion-capture frame (every ``MOCAP_EVERY`` ticks) and the step's outputs. A last chunk with
fewer arms repeats its last arm in the spare lanes and drops their results. A chunk whose arms
differ in substeps, tick length or frame interval runs the scalar kernel instead. Each arm's
signals match the scalar kernel's to 1e-9 relative, its random streams and discrete events
exactly (``tests/test_twin_lanes.py``).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin import vmath as vm
from softarm.twin.core import NWORK, advance, fill_outputs, gripper_logic, store_frame
from softarm.twin.integrator import spool_constants
from softarm.twin.lanes import (
    R_C,
    R_CAP,
    R_CONT,
    R_D,
    R_DEC,
    R_K4,
    R_LINE,
    R_LOAD,
    R_P,
    R_PHI,
    R_PID,
    R_PSUP,
    R_RNG,
    R_SAT,
    R_SP,
    R_USUM,
    R_VD,
    R_VT,
    R_X,
    ROWS,
    L,
    rk4_lanes,
)
from softarm.twin.lanes_tick import (
    delay_line,
    frame_directions,
    sensors,
    torque_noise,
    valve_board,
)
from softarm.twin.mechanics import NC, derive

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@nb.njit(cache=True, error_model="numpy")
def _load(w: F64, lanes: I64, x: F64, d: F64, pid: F64, line: F64,
          rng: NDArray[np.uint64], p: F64) -> None:  # fmt: skip
    """Gather the chunk's arms into the work array, with the per-arm constants."""
    cst, phi = np.empty(NC), np.empty(8)
    for i in range(L):
        a = lanes[i]
        q = p[a]
        for f in range(Ly.NX):
            w[(R_X + f) * L + i] = x[a, f]
        for f in range(P.NP):
            w[(R_P + f) * L + i] = q[f]
        for f in range(Ly.ND):
            w[(R_D + f) * L + i] = d[a, f]
        for ch in range(3):
            for s in range(4):
                w[(R_PID + 4 * ch + s) * L + i] = pid[a, ch, s]
        for r in range(line.shape[1]):
            for ch in range(3):
                w[(R_LINE + 3 * r + ch) * L + i] = line[a, r, ch]
        w[R_RNG * L + i] = vm.u2f(rng[a, 0])
        derive(q, cst)
        for f in range(NC):
            w[(R_C + f) * L + i] = cst[f]
        hs = q[P.H] / int(q[P.NSUB])
        spool_constants(q, hs, phi)
        for f in range(8):
            w[(R_PHI + f) * L + i] = phi[f]
        w[R_VD * L + i] = math.exp(-hs / q[P.TAU_EJ])
        w[(R_VD + 1) * L + i] = math.exp(-hs / (q[P.TAU_VAC] * q[P.VAC_TAU_FACTOR]))
        w[(R_VD + 2) * L + i] = math.exp(-hs / (0.3 * q[P.TAU_VAC]))
        w[(R_VD + 3) * L + i] = math.exp(-hs / q[P.TAU_REL])


@nb.njit(cache=True, error_model="numpy")
def _store(w: F64, lanes: I64, n_real: int, x: F64, d: F64, pid: F64,
           line: F64, rng: NDArray[np.uint64]) -> None:  # fmt: skip
    """Scatter the chunk's real lanes back into the batch arrays."""
    for i in range(n_real):
        a = lanes[i]
        for f in range(Ly.NX):
            x[a, f] = w[(R_X + f) * L + i]
        for f in range(Ly.ND):
            d[a, f] = w[(R_D + f) * L + i]
        for ch in range(3):
            for s in range(4):
                pid[a, ch, s] = w[(R_PID + 4 * ch + s) * L + i]
        for r in range(line.shape[1]):
            for ch in range(3):
                line[a, r, ch] = w[(R_LINE + 3 * r + ch) * L + i]
        rng[a, 0] = vm.f2u(w[R_RNG * L + i])


@nb.njit(cache=True, error_model="numpy")
def _inputs(w: F64, tick: int) -> tuple[bool, bool, bool]:
    """Per lane: supply with ripple, load, the cup's target and decay; whether any lane needs
    the scalar terms (on the tray, another orientation, a leak), whether any is on the tray,
    whether any needs the gripper's checks (on the tray or holding an object)."""
    rare, tray, grip = False, False, False
    for i in range(L):
        q = R_P * L + i
        t = tick * w[q + P.H * L]
        ripple = w[q + P.RIPPLE_AMP * L] * vm.sin(
            w[q + P.RIPPLE_W * L] * t + w[q + P.RIPPLE_PH * L]
        )
        w[R_PSUP * L + i] = w[q + P.PSUP * L] + ripple
        att = w[(R_D + Ly.D_ATTACHED) * L + i] > 0.0
        w[R_LOAD * L + i] = w[(R_D + Ly.D_LOAD) * L + i] if att else 0.0
        cmd = w[(R_D + Ly.D_VAC_CMD) * L + i]
        sealed = w[(R_D + Ly.D_SEALED) * L + i] > 0.0
        vt = w[q + P.PV_EJ * L] if cmd == 2.0 else 0.0
        vt = (w[q + P.PVAC * L] if sealed else w[q + P.PV_OPEN * L]) if cmd == 1.0 else vt
        w[R_VT * L + i] = vt
        ej, vs = w[R_VD * L + i], w[(R_VD + 1) * L + i]
        vo, rl = w[(R_VD + 2) * L + i], w[(R_VD + 3) * L + i]
        dec = (vs if sealed else vo) if cmd == 1.0 else (rl if sealed else ej)
        w[R_DEC * L + i] = ej if cmd == 2.0 else dec
        on = w[(R_D + Ly.D_ON_TRAY) * L + i] > 0.0
        tray |= on
        rare |= on | (w[q + P.GRAV_UPRIGHT * L] == 0.0) | (w[q + P.LEAK_CH * L] >= 0.0)
        grip |= on | (att & (w[(R_D + Ly.D_MOUNTED) * L + i] == 0.0))
    return rare, tray, grip


@nb.njit(cache=True, error_model="numpy")
def _gripper(w: F64, p: F64, lanes: I64, n_real: int, tick: int, xs: F64, ds: F64, ks: F64,
             pos: F64, vel: F64) -> None:  # fmt: skip
    """Step 5 per arm, by :func:`~softarm.twin.core.gripper_logic` (only where it acts)."""
    for i in range(n_real):
        dd = R_D * L + i
        tray = w[dd + Ly.D_ON_TRAY * L] > 0.0
        held = w[dd + Ly.D_ATTACHED * L] > 0.0 and w[dd + Ly.D_MOUNTED * L] == 0.0
        if not (tray or held):
            w[dd + Ly.D_CONTACT * L] = 0.0
            continue
        for f in range(Ly.NX):
            xs[f] = w[(R_X + f) * L + i]
            ks[f] = w[(R_K4 + f) * L + i]
        for f in range(Ly.ND):
            ds[f] = w[dd + f * L]
        gripper_logic(xs, ds, p[lanes[i]], ks, tick, pos, vel)
        w[(R_X + Ly.X_DR) * L + i] = xs[Ly.X_DR]
        for f in range(Ly.ND):
            w[dd + f * L] = ds[f]


@nb.njit(cache=True, error_model="numpy")
def _gather(w: F64, i: int, xs: F64, ds: F64) -> None:
    """Continuous and discrete state of lane ``i`` into the scratch vectors."""
    for f in range(Ly.NX):
        xs[f] = w[(R_X + f) * L + i]
    for f in range(Ly.ND):
        ds[f] = w[(R_D + f) * L + i]


@nb.njit(cache=True, error_model="numpy")
def _chunk(w: F64, lanes: I64, n_real: int, ring: F64, p: F64,
           gains: F64, sp: F64, vac_cmd: F64, ratio: int, tick0: int, meas: F64,
           truth: F64) -> None:  # fmt: skip
    """All steps of the schedule for one loaded chunk."""
    xs, ds, ks = np.empty(Ly.NX), np.empty(Ly.ND), np.empty(Ly.NX)
    pos, vel, rs = np.empty(3), np.empty(3), np.empty(1, dtype=np.uint64)
    q0 = p[lanes[0]]
    h, nsub, every = q0[P.H], int(q0[P.NSUB]), int(q0[P.MOCAP_EVERY])
    hs = h / nsub
    n_line = (w.shape[0] // L - R_LINE) // 3
    for k in range(sp.shape[0]):
        for i in range(L):
            a = lanes[i]
            w[(R_D + Ly.D_VAC_CMD) * L + i] = vac_cmd[k, a]
            w[R_SAT * L + i] = 0.0
            for ch in range(3):
                w[(R_SP + ch) * L + i] = sp[k, a, ch]
                w[(R_USUM + ch) * L + i] = 0.0
        t0 = tick0 + k * ratio
        for j in range(ratio):
            tick = t0 + j
            sensors(w, tick)
            delay_line(w, tick, n_line)
            valve_board(w, gains, tick)
            torque_noise(w)
            rare, tray, grip = _inputs(w, tick)
            if not rare:
                for i in range(L):
                    w[R_CONT * L + i] = 0.0
            for _ in range(nsub):
                rk4_lanes(w, hs, p, lanes, rare, tray)
            for ch in range(3):
                for i in range(L):
                    gp = w[(R_X + Ly.X_P + ch) * L + i] - w[(R_P + P.PATM) * L + i]
                    pm = (R_D + Ly.D_PMAX) * L + i
                    w[pm] = gp if gp > w[pm] else w[pm]
            if grip:
                _gripper(w, p, lanes, n_real, tick + 1, xs, ds, ks, pos, vel)
            else:
                for i in range(L):
                    w[(R_D + Ly.D_CONTACT) * L + i] = 0.0
            if (tick + 1) % every == 0:
                frame_directions(w)
                for i in range(n_real):
                    ds[Ly.D_FRAME] = w[(R_D + Ly.D_FRAME) * L + i]
                    nx, ny = w[R_CAP * L + i], w[(R_CAP + 1) * L + i]
                    nz = w[(R_CAP + 2) * L + i]
                    drop = w[(R_CAP + 3) * L + i] > 0.0
                    store_frame(ds, ring[lanes[i]], tick + 1, nx, ny, nz, drop)
                    w[(R_D + Ly.D_FRAME) * L + i] = ds[Ly.D_FRAME]
        for i in range(n_real):
            a = lanes[i]
            sat = w[R_SAT * L + i]
            w[(R_D + Ly.D_SAT) * L + i] += sat
            _gather(w, i, xs, ds)
            rs[0] = vm.f2u(w[R_RNG * L + i])
            fill_outputs(xs, ds, ring[a], p[a], rs, t0 + ratio, sat, meas[k, a], truth[k, a])
            w[R_RNG * L + i] = vm.u2f(rs[0])
            for ch in range(3):
                meas[k, a, Ly.M_U + ch] = w[(R_USUM + ch) * L + i] / max(ratio, 1)


@nb.njit(cache=True, error_model="numpy")
def _uniform(p: F64, lanes: I64) -> bool:
    """Whether the chunk's arms share substeps, tick length and frame interval."""
    a0 = lanes[0]
    for i in range(L):
        a = lanes[i]
        if p[a, P.NSUB] != p[a0, P.NSUB] or p[a, P.H] != p[a0, P.H]:
            return False
        if p[a, P.MOCAP_EVERY] != p[a0, P.MOCAP_EVERY]:
            return False
    return True


@nb.njit(cache=True, parallel=True, error_model="numpy")
def advance_lanes_schedule(x: F64, d: F64, pid: F64, ring: F64, rng: NDArray[np.uint64],
                           p: F64, gains: F64, sp: F64, line: F64, vac_cmd: F64, ratio: int,
                           tick0: int, meas: F64, truth: F64) -> None:  # fmt: skip
    """:func:`~softarm.twin.core.advance_batch_schedule` (same arguments and results) with
    the arms across SIMD lanes, chunks of :data:`~softarm.twin.lanes.L` arms in parallel."""
    n_arms = x.shape[0]
    n_chunks = (n_arms + L - 1) // L
    for c in nb.prange(n_chunks):
        lanes = np.empty(L, dtype=np.int64)
        for i in range(L):
            lanes[i] = min(c * L + i, n_arms - 1)
        n_real = min(L, n_arms - c * L)
        if not _uniform(p, lanes):
            log, work = np.zeros((1, Ly.NL)), np.empty(NWORK)
            for i in range(n_real):
                a = lanes[i]
                for k in range(sp.shape[0]):
                    advance(x[a], d[a], pid[a], ring[a], rng[a], p[a], gains, sp[k, a],
                            line[a], vac_cmd[k, a], ratio, tick0 + k * ratio, meas[k, a],
                            truth[k, a], log, False, work)  # fmt: skip
            continue
        w = np.empty((ROWS + 3 * line.shape[1]) * L)
        _load(w, lanes, x, d, pid, line, rng, p)
        _chunk(w, lanes, n_real, ring, p, gains, sp, vac_cmd, ratio, tick0, meas, truth)
        _store(w, lanes, n_real, x, d, pid, line, rng)
