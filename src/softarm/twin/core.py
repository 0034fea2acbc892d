"""The twin's 1 kHz loop: valve board (PID), physics, gripper, sensors (compiled).

Per inner tick k (see :mod:`softarm.timing`):

1. the pressure sensors sample the chambers (noise, quantisation);
2. the setpoints pass the transport delay line (``line``, a ring buffer of D + 1 rows of
   three setpoints: the board uses at tick k the setpoints given at tick k − D; D = 0 with one
   row, no delay), then the valve board clamps them to [0, p_max], trips to vent (latched) if
   a measured pressure exceeds the trip level, and runs the three PID loops;
3. the band-limited torque noise is updated;
4. the continuous state is integrated over [k h, (k+1) h) with the valve commands held
   (``NSUB`` steps of :func:`~softarm.twin.integrator.rk4_step`: spools and vacuum exact);
5. the gripper's discrete logic runs (seal, attach, release, holding-force check, tray
   collision);
6. if (k+1) is a motion-capture tick, a frame of the state at (k+1) h is captured into the
   ring buffer (noise, dropouts); it becomes available ``MOCAP_LAT`` ticks later.

Random numbers come from a per-arm xorshift64* generator stored with the arm, so a batch gives
the same signals as the same arms run one by one, whatever the threading.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from softarm.control.pressure_pid import S_INIT, S_PREV, pid_step
from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin.borrow import borrow
from softarm.twin.integrator import rk4_step, spool_constants
from softarm.twin.mechanics import NC, angular_offset, contact_force, derive
from softarm.twin.packing import BAR

F64 = NDArray[np.float64]
#: :func:`~softarm.control.pressure_pid.pid_step` (the same Python function) inlined into the
#: tick loop by numba, so that the loop state's arrays reach it without a call boundary.
_pid = nb.njit(error_model="numpy", inline="always")(pid_step.py_func)


@nb.njit(cache=True, error_model="numpy")
def rand_u01(rng: NDArray[np.uint64]) -> float:
    """Uniform (0, 1) from the arm's xorshift64* state (updated in place)."""
    s = rng[0]
    s ^= s >> np.uint64(12)
    s ^= s << np.uint64(25)
    s ^= s >> np.uint64(27)
    rng[0] = s
    v = (s * np.uint64(2685821657736338717)) >> np.uint64(11)
    return (float(v) + 0.5) / 9007199254740992.0


@nb.njit(cache=True, error_model="numpy")
def rand_normal(rng: NDArray[np.uint64]) -> float:
    """Standard normal by Box–Muller."""
    u1 = rand_u01(rng)
    u2 = rand_u01(rng)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@nb.njit(cache=True, error_model="numpy")
def tip_position(a: float, b: float, rad: float, out: F64) -> None:
    """Tip position [m]: R n with n = (sin β, −cos β sin α, cos β cos α), e_x up."""
    out[0] = rad * math.sin(b)
    out[1] = -rad * math.cos(b) * math.sin(a)
    out[2] = rad * math.cos(b) * math.cos(a)


@nb.njit(cache=True, error_model="numpy")
def vacuum_dynamics(cmd: float, sealed: float, p: F64) -> tuple[float, float]:
    """Target pressure [Pa gauge] and time constant [s] of the cup for the current command."""
    if cmd == 2.0:
        return p[P.PV_EJ], p[P.TAU_EJ]
    if cmd == 1.0:
        if sealed > 0.0:
            return p[P.PVAC], p[P.TAU_VAC] * p[P.VAC_TAU_FACTOR]
        return p[P.PV_OPEN], 0.3 * p[P.TAU_VAC]
    if sealed > 0.0:
        return 0.0, p[P.TAU_REL]
    return 0.0, p[P.TAU_EJ]


@nb.njit(cache=True, error_model="numpy")
def gripper_logic(x: F64, d: F64, p: F64, dxl: F64, tick: int, pos: F64, vel: F64) -> None:
    """Seal, attach, release, holding-force and tray-collision checks after a tick."""
    a, b = x[Ly.X_ALPHA], x[Ly.X_BETA]
    rad = p[P.R0] + x[Ly.X_R]
    pv = x[Ly.X_PVAC]
    cmd = d[Ly.D_VAC_CMD]
    mass = p[P.OBJ_MASS]
    if d[Ly.D_ON_TRAY] > 0.0:
        f = contact_force(a, b, rad, p)
        d[Ly.D_CONTACT] = f
        if d[Ly.D_SEALED] == 0.0 and cmd == 1.0 and f >= p[P.SEAL_F]:
            off = angular_offset(a, b, p)
            if off * rad <= p[P.SEAL_LAT] and off <= p[P.SEAL_TILT]:
                d[Ly.D_SEALED] = 1.0
                d[Ly.D_SEALED_ONCE] = 1.0
                d[Ly.D_SEAL_TICK] = tick
        # the object lifts off the tray once the vacuum holds 3x its weight (until then the
        # tray carries it, pressed by the cup); the vacuum keeps building toward its final value
        if d[Ly.D_SEALED] > 0.0 and -pv * p[P.A_CUP] >= 3.0 * mass * p[P.G]:
            d[Ly.D_ATTACHED] = 1.0
            d[Ly.D_ON_TRAY] = 0.0
            d[Ly.D_LOAD] = mass
        return
    d[Ly.D_CONTACT] = 0.0
    if d[Ly.D_ATTACHED] == 0.0 or d[Ly.D_MOUNTED] > 0.0:
        return
    # holding force against gravity plus the tip's acceleration (tangential + centripetal)
    cb = math.cos(b)
    da, db = x[Ly.X_DALPHA], x[Ly.X_DBETA]
    acc_t = rad * math.sqrt(dxl[Ly.X_DALPHA] ** 2 * cb * cb + dxl[Ly.X_DBETA] ** 2)
    acc_c = rad * (db * db + cb * cb * da * da)
    need = d[Ly.D_LOAD] * (p[P.G] + math.sqrt(acc_t * acc_t + acc_c * acc_c))
    hold = -pv * p[P.A_CUP]
    if hold < need or pv > p[P.PV_RELEASE]:
        tip_position(a, b, rad, pos)
        # tip velocity by differentiating the position numerically over one microsecond
        eps = 1e-6
        tip_position(a + da * eps, b + db * eps, rad + x[Ly.X_DR] * eps, vel)
        for i in range(3):
            vel[i] = (vel[i] - pos[i]) / eps
        if cmd == 2.0 and d[Ly.D_LOAD] > 0.0:
            dv = p[P.EJ_IMPULSE] * p[P.EJ_FACTOR] / d[Ly.D_LOAD]
            for i in range(3):
                vel[i] += dv * pos[i] / rad
            x[Ly.X_DR] -= p[P.EJ_IMPULSE] * p[P.EJ_FACTOR] / p[P.M]
        for i in range(3):
            d[Ly.D_REL_POS + i] = pos[i]
            d[Ly.D_REL_VEL + i] = vel[i]
        d[Ly.D_REL_TICK] = tick
        d[Ly.D_RELEASED] = 1.0
        if cmd == 1.0:
            d[Ly.D_LOST] = 1.0
        d[Ly.D_ATTACHED] = 0.0
        d[Ly.D_SEALED] = 0.0
        d[Ly.D_LOAD] = 0.0
        return
    # tray collision: the held object must rise above the rim before it leaves its slot
    dal = abs(a - p[P.OBJ_A])
    if dal < p[P.TRAY_W] and d[Ly.D_RELEASED] == 0.0:
        rel_b = b - p[P.OBJ_B]
        if (dal > p[P.SLOT_W] and rel_b < p[P.RIM]) or rel_b < -math.radians(2.0):
            d[Ly.D_COLLISION] = 1.0


@nb.njit(cache=True, error_model="numpy")
def capture_frame(x: F64, d: F64, ring: F64, p: F64, rng: NDArray[np.uint64], tick: int) -> None:
    """Capture one motion-capture frame of the tip at ``tick`` into the ring buffer: the tip
    direction R n(α + φ_α, β + φ_β) with marker noise, a dropout draw, :func:`store_frame`."""
    a = x[Ly.X_ALPHA] + x[Ly.X_PHI_A] * p[P.E_FLEX]
    b = x[Ly.X_BETA] + x[Ly.X_PHI_B] * p[P.E_FLEX]
    rad = p[P.R0] + x[Ly.X_R]
    nx = rad * math.sin(b)
    ny = -rad * math.cos(b) * math.sin(a)
    nz = rad * math.cos(b) * math.cos(a)
    if p[P.E_MNOISE] > 0.0:
        s = p[P.MARKER_NOISE]
        nx += s * rand_normal(rng)
        ny += s * rand_normal(rng)
        nz += s * rand_normal(rng)
    dropped = p[P.E_MDROP] > 0.0 and rand_u01(rng) < p[P.DROP_P]
    store_frame(d, ring, tick, nx, ny, nz, dropped)


@nb.njit(cache=True, error_model="numpy")
def store_frame(
    d: F64, ring: F64, tick: int, nx: float, ny: float, nz: float, dropped: bool
) -> None:
    """Count the frame and store it at its ring row: the angles β = asin(n_x/|n|),
    α = atan2(−n_y, n_z) and the radius R = |n| [m] (the elongation, pivot to tip) of the
    measured tip vector, or NaN and not valid if ``dropped``."""
    d[Ly.D_FRAME] += 1.0
    row = int(d[Ly.D_FRAME]) % Ly.RING
    ring[row, Ly.R_TICK] = tick
    ring[row, Ly.R_FRAME] = d[Ly.D_FRAME]
    if dropped:
        ring[row, Ly.R_VALID] = 0.0
        ring[row, Ly.R_ALPHA] = np.nan
        ring[row, Ly.R_BETA] = np.nan
        ring[row, Ly.R_RADIUS] = np.nan
        return
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    ring[row, Ly.R_VALID] = 1.0
    ring[row, Ly.R_RADIUS] = norm
    ring[row, Ly.R_BETA] = math.asin(nx / norm)
    ring[row, Ly.R_ALPHA] = math.atan2(-ny, nz)


#: Length of the scratch vector :func:`advance` uses (four RK stages and a trial state,
#: the spool propagators over h/2 and h, six three-vectors and room to spare, the constants
#: of :func:`~softarm.twin.mechanics.derive`).
NWORK = 5 * Ly.NX + 8 + 8 * 3 + NC


@nb.njit(cache=True, error_model="numpy")
def advance(
    x: F64,
    d: F64,
    pid: F64,
    ring: F64,
    rng: NDArray[np.uint64],
    p: F64,
    gains: F64,
    sp: F64,
    line: F64,
    vac_cmd: float,
    n_ticks: int,
    tick0: int,
    meas: F64,
    truth: F64,
    log: F64,
    do_log: bool,
    work: F64,
) -> None:
    """Advance one arm by ``n_ticks`` inner ticks from tick ``tick0`` (in place).

    ``sp`` holds the three pressure setpoints [bar gauge], ``line`` ((D + 1) × 3) the transport
    delay line of D ticks (row ``tick mod (D + 1)`` is written with ``sp`` and the row of
    ``tick + 1``, written D ticks earlier, is read), ``vac_cmd`` the gripper command;
    ``meas`` and ``truth`` receive the vectors at tick ``tick0 + n_ticks`` (layout in
    :mod:`softarm.twin.layout`); ``log`` (n_ticks × NL) the per-tick signals if ``do_log``.
    ``work`` (length :data:`NWORK`) is the scratch, kept by the caller so that a call allocates
    nothing. The loop runs on borrowed views of the arrays (:mod:`softarm.twin.borrow`: no
    reference counting per tick; the caller's references keep the arrays alive).
    """
    x, d, pid, ring, rng, p = (
        borrow(x),
        borrow(d),
        borrow(pid),
        borrow(ring),
        borrow(rng),
        borrow(p),
    )
    gains, sp, line, meas, truth = (
        borrow(gains),
        borrow(sp),
        borrow(line),
        borrow(meas),
        borrow(truth),
    )
    log, wk = borrow(log), borrow(work)
    nx = Ly.NX
    k1, k2, k3, k4 = wk[0:nx], wk[nx : 2 * nx], wk[2 * nx : 3 * nx], wk[3 * nx : 4 * nx]
    tmp = wk[4 * nx : 5 * nx]
    o = 5 * nx
    phi = wk[o : o + 8]
    o += 8
    u, pm, spc = wk[o : o + 3], wk[o + 3 : o + 6], wk[o + 6 : o + 9]
    pos, vel, u_sum = wk[o + 9 : o + 12], wk[o + 12 : o + 15], wk[o + 15 : o + 18]
    cst = wk[o + 24 : o + 24 + NC]
    derive(p, cst)
    u_sum[:] = 0.0
    h = p[P.H]
    nsub = int(p[P.NSUB])
    hs = h / nsub
    spool_constants(p, hs, phi)
    last_vtau = -1.0
    vac_decay = 0.0
    d[Ly.D_VAC_CMD] = vac_cmd
    every = int(p[P.MOCAP_EVERY])
    n_line = line.shape[0]
    sat_count = 0
    pid_rows = (pid[0], pid[1], pid[2])  # the loops' states, viewed once per call
    for j in range(n_ticks):
        tick = tick0 + j
        # 1. pressure sensors
        for i in range(3):
            g = x[Ly.X_P + i] - p[P.PATM]
            if p[P.E_SNOISE] > 0.0:
                g += p[P.SENS_NOISE] * rand_normal(rng)
                g = p[P.SENS_Q] * math.floor(g / p[P.SENS_Q] + 0.5)
            pm[i] = g / BAR
            if p[P.PNAN_CH] == i and p[P.PNAN_T0] <= tick < p[P.PNAN_T1]:
                pm[i] = np.nan  # injected sensor fault
            if not math.isfinite(pm[i]):
                # the valve board rejects a non-finite sample and keeps the last good one
                d[Ly.D_REJECTED] += 1.0
                pm[i] = pid[i, S_PREV] if pid[i, S_INIT] > 0.0 else 0.0
            if pm[i] * BAR > p[P.PTRIP]:
                d[Ly.D_TRIPPED] = 1.0
        # 2. transport delay line, then the valve board: clamp, trip, PID
        if n_line > 1:
            for i in range(3):
                line[tick % n_line, i] = sp[i]
        for i in range(3):
            s = sp[i] if n_line == 1 else line[(tick + 1) % n_line, i]
            if not (s == s):  # NaN setpoint: vent
                s = 0.0
            spc[i] = min(max(s, 0.0), p[P.PMAX] / BAR)
            if d[Ly.D_TRIPPED] > 0.0:
                u[i] = -1.0
            else:
                u[i] = _pid(gains, pid_rows[i], spc[i], pm[i])
                if p[P.SAT_CH] == i and p[P.SAT_T0] <= tick < p[P.SAT_T1]:
                    u[i] = p[P.SAT_U]  # injected valve fault (stuck spool command)
            if abs(u[i]) >= gains[4]:
                sat_count += 1
            u_sum[i] += u[i]
            if p[P.E_PNEU] == 0.0:
                x[Ly.X_P + i] = spc[i] * BAR + p[P.PATM]
        # 3. torque noise (first-order band-limited)
        aa = p[P.TN_A]
        bb = p[P.TN_SIGMA] * math.sqrt(1.0 - aa * aa)
        if bb > 0.0:
            d[Ly.D_TN_A] = aa * d[Ly.D_TN_A] + bb * rand_normal(rng)
            d[Ly.D_TN_B] = aa * d[Ly.D_TN_B] + bb * rand_normal(rng)
        # 4. physics
        t = tick * h
        p_sup = p[P.PSUP] + p[P.RIPPLE_AMP] * math.sin(p[P.RIPPLE_W] * t + p[P.RIPPLE_PH])
        load = d[Ly.D_LOAD] if d[Ly.D_ATTACHED] > 0.0 else 0.0
        vt, vtau = vacuum_dynamics(d[Ly.D_VAC_CMD], d[Ly.D_SEALED], p)
        if vtau != last_vtau:
            last_vtau = vtau
            vac_decay = math.exp(-hs / vtau)
        tna, tnb = d[Ly.D_TN_A], d[Ly.D_TN_B]
        for _ in range(nsub):
            rk4_step(
                x,
                p,
                cst,
                u,
                load,
                d[Ly.D_ON_TRAY],
                p_sup,
                vt,
                vac_decay,
                tna,
                tnb,
                hs,
                phi,
                k1,
                k2,
                k3,
                k4,
                tmp,
            )
        for i in range(3):
            gp = x[Ly.X_P + i] - p[P.PATM]
            if gp > d[Ly.D_PMAX]:
                d[Ly.D_PMAX] = gp
        # 5. gripper (k4: derivative at the end of the last substep)
        gripper_logic(x, d, p, k4, tick + 1, pos, vel)
        # 6. motion capture of the state at tick + 1
        if (tick + 1) % every == 0:
            capture_frame(x, d, ring, p, rng, tick + 1)
        if do_log:
            for i in range(3):
                log[j, Ly.L_SP + i] = spc[i]
                log[j, Ly.L_PMEAS + i] = pm[i]
                log[j, Ly.L_PTRUE + i] = (x[Ly.X_P + i] - p[P.PATM]) / BAR
                log[j, Ly.L_U + i] = u[i]
            log[j, Ly.L_ALPHA] = x[Ly.X_ALPHA]
            log[j, Ly.L_BETA] = x[Ly.X_BETA]
    d[Ly.D_SAT] += sat_count
    now = tick0 + n_ticks
    fill_outputs(x, d, ring, p, rng, now, sat_count, meas, truth)
    for i in range(3):
        meas[Ly.M_U + i] = u_sum[i] / max(n_ticks, 1)


@nb.njit(cache=True, error_model="numpy")
def fill_outputs(
    x: F64,
    d: F64,
    ring: F64,
    p: F64,
    rng: NDArray[np.uint64],
    now: int,
    sat_count: int,
    meas: F64,
    truth: F64,
) -> None:
    """Write the measurement (newest available frame, fresh pressure samples) and truth."""
    best = -1
    best_tick = -1.0
    lat = p[P.MOCAP_LAT]
    for row in range(Ly.RING):
        ct = ring[row, Ly.R_TICK]
        if ring[row, Ly.R_FRAME] >= 0.0 and ct + lat <= now and (best < 0 or ct > best_tick):
            best_tick = ct
            best = row
    meas[Ly.M_TICK] = now
    if best >= 0:
        meas[Ly.M_FRAME] = ring[best, Ly.R_FRAME]
        meas[Ly.M_CAPTURE_TICK] = ring[best, Ly.R_TICK]
        meas[Ly.M_ALPHA] = ring[best, Ly.R_ALPHA]
        meas[Ly.M_BETA] = ring[best, Ly.R_BETA]
        meas[Ly.M_VALID] = ring[best, Ly.R_VALID]
        meas[Ly.M_RADIUS] = ring[best, Ly.R_RADIUS]
    else:
        meas[Ly.M_FRAME] = -1.0
        meas[Ly.M_CAPTURE_TICK] = -1.0
        meas[Ly.M_ALPHA] = np.nan
        meas[Ly.M_BETA] = np.nan
        meas[Ly.M_VALID] = 0.0
        meas[Ly.M_RADIUS] = np.nan
    for i in range(3):
        g = x[Ly.X_P + i] - p[P.PATM]
        if p[P.E_SNOISE] > 0.0:
            g += p[P.SENS_NOISE] * rand_normal(rng)
            g = p[P.SENS_Q] * math.floor(g / p[P.SENS_Q] + 0.5)
        meas[Ly.M_P + i] = g / BAR
        truth[Ly.T_P + i] = (x[Ly.X_P + i] - p[P.PATM]) / BAR
    meas[Ly.M_PVAC] = x[Ly.X_PVAC] / BAR
    meas[Ly.M_TRIPPED] = d[Ly.D_TRIPPED]
    meas[Ly.M_SAT] = sat_count
    truth[Ly.T_ALPHA] = x[Ly.X_ALPHA]
    truth[Ly.T_BETA] = x[Ly.X_BETA]
    truth[Ly.T_DALPHA] = x[Ly.X_DALPHA]
    truth[Ly.T_DBETA] = x[Ly.X_DBETA]
    truth[Ly.T_R] = p[P.R0] + x[Ly.X_R]
    truth[Ly.T_PVAC] = x[Ly.X_PVAC] / BAR
    truth[Ly.T_ATTACHED] = d[Ly.D_ATTACHED]
    truth[Ly.T_SEALED] = d[Ly.D_SEALED]
    truth[Ly.T_COLLISION] = d[Ly.D_COLLISION]
    truth[Ly.T_TIP_ALPHA] = x[Ly.X_ALPHA] + x[Ly.X_PHI_A] * p[P.E_FLEX]
    truth[Ly.T_TIP_BETA] = x[Ly.X_BETA] + x[Ly.X_PHI_B] * p[P.E_FLEX]
    truth[Ly.T_LOAD] = d[Ly.D_LOAD] if d[Ly.D_ATTACHED] > 0.0 else 0.0


@nb.njit(cache=True, parallel=True, error_model="numpy")
def advance_batch_schedule(
    x: F64,
    d: F64,
    pid: F64,
    ring: F64,
    rng: NDArray[np.uint64],
    p: F64,
    gains: F64,
    sp: F64,
    line: F64,
    vac_cmd: F64,
    ratio: int,
    tick0: int,
    meas: F64,
    truth: F64,
) -> None:
    """A whole open-loop schedule for a batch: ``sp`` (steps, arms, 3), ``line`` (arms, D + 1,
    3) the delay lines, ``vac_cmd`` (steps, arms); ``meas`` (steps, arms, NM) and ``truth``
    (steps, arms, NT) receive every outer step.

    Each thread runs its arms through all steps, so there is no synchronisation per step (the
    Monte-Carlo campaigns and the batch benchmark use this; a closed-loop batch runs schedules
    of one step).
    """
    n_arms = x.shape[0]
    n_steps = sp.shape[0]
    for i in nb.prange(n_arms):
        log = np.zeros((1, Ly.NL))
        work = np.empty(NWORK)
        for k in range(n_steps):
            advance(
                x[i],
                d[i],
                pid[i],
                ring[i],
                rng[i],
                p[i],
                gains,
                sp[k, i],
                line[i],
                vac_cmd[k, i],
                ratio,
                tick0 + k * ratio,
                meas[k, i],
                truth[k, i],
                log,
                False,
                work,
            )
