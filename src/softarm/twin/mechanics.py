"""Right-hand side of the twin's continuous dynamics (compiled).

Mechanics (extrinsic Euler angles α about the vertical axis, β elevation; link direction
n = (sin β, −cos β sin α, cos β cos α), e_x up). With J = (m + M/4) R², R = R0 + r and the
rigid part J_r = J − μ (M/4) R² when the flexible mode carries the fraction μ of the link's
inertia, written here for the paper's upright arm (gravity along −e_x):

.. math::

    J_r \\cos^2\\!\\beta\\,\\ddot\\alpha &= \\tau_\\alpha
        - \\dot J_r \\cos^2\\!\\beta\\,\\dot\\alpha
        + 2 J_r \\sin\\beta\\cos\\beta\\,\\dot\\alpha\\dot\\beta \\\\
    J_r \\ddot\\beta &= \\tau_\\beta - \\dot J_r\\dot\\beta
        - J_r \\sin\\beta\\cos\\beta\\,\\dot\\alpha^2 - (M/2 + m) g R \\cos\\beta \\\\
    (M + m)\\ddot r &= (m + M/4) R(\\dot\\beta^2 + \\cos^2\\!\\beta\\,\\dot\\alpha^2)
        - (M/2 + m) g\\sin\\beta - k_r (r - r_{rest}) - c_r \\dot r - F_{contact}

τ_i collects the bellows torque η_g(q)·Σ_j c_j p_j in gauge pressure, with the lever
directions c_j = (sin φ_j, −cos φ_j) of ``twin.mechanics.bellows_angles_deg`` (eqs. 6-7 of the
paper for 0°, 120°, 240°, evaluated there as written), the joint
spring −k(p_mean)(1 + c₃ (θ/θ_lim)²) θ, damping −d θ̇, the Prony branches −Σ z_j
(ż_j = k_j θ̇ − z_j/τ_j), the joint-limit spring, the flexible-mode reaction k_f φ + c_f φ̇
and band-limited torque noise. For another gravity direction ĝ (``twin.mechanics.orientation``)
the gravity terms are the generalised forces of V = −(M/2 + m) g R (n·ĝ), i.e.
(M/2 + m) g (R ∂n/∂α·ĝ, R ∂n/∂β·ĝ, n·ĝ) on (α, β, r) (:func:`gravity_factors`).
The flexible mode (distal inertia J_f = μ (M/4) R² at θ + φ) obeys
J_f(θ̈ + φ̈) = −k_f φ − c_f φ̇. The rest length r_rest grows with the lower pressure bound
p̄ = min(p_A, p_B, p_C), the parametrisation of the paper's Fig. 9 (R0 = 347.9 mm at
p̄ = 1.0 bar to 353.9 mm at 1.2 bar at any pose), while the joint stiffness follows the mean.
Bellows volumes V_i = V0 + η(c_i·q) + A_ax r follow from virtual work (τ·dq = Σ p_i dV_i).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from softarm.twin import pidx as P
from softarm.twin.layout import (
    X_ALPHA,
    X_BETA,
    X_DALPHA,
    X_DBETA,
    X_DPHI_A,
    X_DPHI_B,
    X_DR,
    X_DSPOOL,
    X_P,
    X_PHI_A,
    X_PHI_B,
    X_PVAC,
    X_R,
    X_SPOOL,
    X_ZA,
    X_ZB,
)
from softarm.twin.packing import RHO0, T0
from softarm.twin.pneumatics import chamber_rate, laminar_slope, mass_flow_k, spool_opening

S3 = math.sqrt(3.0) / 2.0
# The bellows' torque in (α, β) is τ = η Σ p_i c_i with the packed lever directions
# c_i = (LEV_A[i], LEV_B[i]); the paper's placement evaluates eqs. 6-7 as written (bit for bit).


#: Constants derived from the packed parameters (:func:`derive`), once per call of the tick loop
#: rather than in every evaluation of :func:`rhs`: 1/θ_lim², 1/τ₁, 1/τ₂ of the Prony branches,
#: C ρ0 √(T0/T) of the valve and of the leak, 1/(1 − b) and the laminar slope of φ.
C_INV_QLIM2, C_INV_PT1, C_INV_PT2, C_FLOW, C_LEAK, C_INV_1MB, C_LAM_SLOPE = range(7)
NC = 7


@nb.njit(cache=True, error_model="numpy")
def derive(p: NDArray[np.float64], c: NDArray[np.float64]) -> None:
    """Fill ``c`` (length :data:`NC`) from the packed parameters ``p``."""
    c[C_INV_QLIM2] = 1.0 / (p[P.QLIM] * p[P.QLIM])
    c[C_INV_PT1] = 1.0 / p[P.PT1]
    c[C_INV_PT2] = 1.0 / p[P.PT2]
    rho_t = RHO0 * math.sqrt(T0 / p[P.TEMP])
    c[C_FLOW] = p[P.CSON] * rho_t
    c[C_LEAK] = p[P.LEAK_C] * rho_t
    c[C_INV_1MB] = 1.0 / (1.0 - p[P.BCRIT])
    c[C_LAM_SLOPE] = laminar_slope(p[P.BCRIT], p[P.PR_LAM])


@nb.njit(cache=True, error_model="numpy", inline="always")
def gravity_factors(a: float, b: float, p: NDArray[np.float64]) -> tuple[float, float, float]:
    """n·ĝ, ∂n/∂α·ĝ and ∂n/∂β·ĝ for the packed gravity direction ĝ [-].

    With the potential V = −(M/2 + m) g R (n·ĝ), gravity's generalised forces on (α, β, r) are
    (M/2 + m) g (R ∂n/∂α·ĝ, R ∂n/∂β·ĝ, n·ĝ); for ĝ = −e_x they are the paper's
    (0, −(M/2 + m) g R cos β, −(M/2 + m) g sin β).
    """
    gx, gy, gz = p[P.GDIR], p[P.GDIR + 1], p[P.GDIR + 2]
    sa, ca = math.sin(a), math.cos(a)
    sb, cb = math.sin(b), math.cos(b)
    n_dot = sb * gx - cb * sa * gy + cb * ca * gz
    d_alpha = -cb * (ca * gy + sa * gz)
    d_beta = cb * gx + sb * (sa * gy - ca * gz)
    return n_dot, d_alpha, d_beta


@nb.njit(cache=True, error_model="numpy", inline="always")
def joint_torque(
    theta: float, dtheta: float, k: float, p: NDArray[np.float64], inv_qlim2: float
) -> float:
    """Elastic, damping and limit torque of one axis of the silicone joint [N·m]
    (``inv_qlim2`` = 1/θ_lim²)."""
    cubic = 1.0 + p[P.C3] * p[P.E_CUBIC] * (theta * theta * inv_qlim2)
    tau = -k * cubic * theta - p[P.DAMP] * p[P.E_DAMP] * dtheta
    if p[P.E_LIM] > 0.0:
        excess = abs(theta) - p[P.QLIM]
        if excess > 0.0:
            s = 1.0 if theta > 0.0 else -1.0
            tau -= s * p[P.KLIM] * excess + p[P.CLIM] * dtheta
    return tau


@nb.njit(cache=True, error_model="numpy", inline="always")
def rhs(
    x: NDArray[np.float64],
    dx: NDArray[np.float64],
    p: NDArray[np.float64],
    c: NDArray[np.float64],
    u: NDArray[np.float64],
    load: float,
    on_tray: float,
    p_supply: float,
    vac_target: float,
    vac_tau: float,
    tn_a: float,
    tn_b: float,
) -> None:
    """Time derivative of the continuous state ``x`` into ``dx`` (SI units); ``c`` holds the
    constants :func:`derive` computed from ``p``."""
    a, b, da, db = x[X_ALPHA], x[X_BETA], x[X_DALPHA], x[X_DBETA]
    r = x[X_R]
    dr = x[X_DR] if p[P.E_AXIAL] > 0.0 else 0.0
    big_m = p[P.M]
    rad = p[P.R0] + r
    jc_coef = load + big_m / 4.0
    # the flexible mode carries a fraction μ of the link's inertia; the load is rigid with the
    # rest, so the mode stays near its unloaded frequency (12 Hz → ~11 Hz with 0.2 kg)
    mu = p[P.FLEX_MU] * p[P.E_FLEX]
    jf_coef = mu * big_m / 4.0
    jr = (jc_coef - jf_coef) * rad * rad
    jf = jf_coef * rad * rad
    djr = 2.0 * (jc_coef - jf_coef) * rad * dr
    grav = (big_m / 2.0 + load) * p[P.G] * p[P.E_GRAV]
    cb, sb = math.cos(b), math.sin(b)

    pg_a = x[X_P] - p[P.PATM]
    pg_b = x[X_P + 1] - p[P.PATM]
    pg_c = x[X_P + 2] - p[P.PATM]
    p_mean = (pg_a + pg_b + pg_c) / 3.0
    if p[P.E_KP] > 0.0:
        k = p[P.KM] + p[P.KAPPA] * p_mean
    else:
        k = p[P.KM] + p[P.KAPPA] * p[P.AX_PREF]
    inv_qlim2 = c[C_INV_QLIM2]
    q2 = (a * a + b * b) * inv_qlim2
    eta = p[P.ETA] * p[P.ETA_FACTOR] * (1.0 - p[P.ETA_SHRINK] * p[P.E_SHRINK] * q2)
    if p[P.BELLOWS_PAPER] > 0.0:
        tau_a = eta * S3 * (pg_b - pg_c) + joint_torque(a, da, k, p, inv_qlim2) + tn_a
        tau_b = eta * (-pg_a + 0.5 * (pg_b + pg_c)) + joint_torque(b, db, k, p, inv_qlim2) + tn_b
    else:
        la, lb = P.LEV_A, P.LEV_B
        tq_a = p[la] * pg_a + p[la + 1] * pg_b + p[la + 2] * pg_c
        tq_b = p[lb] * pg_a + p[lb + 1] * pg_b + p[lb + 2] * pg_c
        tau_a = eta * tq_a + joint_torque(a, da, k, p, inv_qlim2) + tn_a
        tau_b = eta * tq_b + joint_torque(b, db, k, p, inv_qlim2) + tn_b

    # Prony branches (viscoelastic joint states)
    ve = p[P.E_VE]
    za1, za2, zb1, zb2 = x[X_ZA], x[X_ZA + 1], x[X_ZB], x[X_ZB + 1]
    tau_a -= ve * (za1 + za2)
    tau_b -= ve * (zb1 + zb2)
    i1, i2 = c[C_INV_PT1], c[C_INV_PT2]
    dx[X_ZA] = ve * (p[P.PK1] * da - za1 * i1)
    dx[X_ZA + 1] = ve * (p[P.PK2] * da - za2 * i2)
    dx[X_ZB] = ve * (p[P.PK1] * db - zb1 * i1)
    dx[X_ZB + 1] = ve * (p[P.PK2] * db - zb2 * i2)

    # flexible mode reaction on the rigid part
    phi_a, phi_b, dphi_a, dphi_b = x[X_PHI_A], x[X_PHI_B], x[X_DPHI_A], x[X_DPHI_B]
    f_a = p[P.FLEX_K] * phi_a + p[P.FLEX_C] * dphi_a
    f_b = p[P.FLEX_K] * phi_b + p[P.FLEX_C] * dphi_b
    if mu > 0.0:
        tau_a += f_a
        tau_b += f_b

    upright = p[P.GRAV_UPRIGHT] > 0.0
    if upright:
        g_ax = -sb  # n·ĝ for ĝ = -e_x
    else:
        g_ax, g_a, g_b = gravity_factors(a, b, p)
        tau_a += grav * rad * g_a
        tau_b += grav * rad * g_b
    dda = (tau_a - djr * cb * cb * da + 2.0 * jr * sb * cb * da * db) / (jr * cb * cb)
    if upright:
        ddb = (tau_b - djr * db - jr * sb * cb * da * da - grav * rad * cb) / jr
    else:
        ddb = (tau_b - djr * db - jr * sb * cb * da * da) / jr
    dx[X_ALPHA] = da
    dx[X_BETA] = db
    dx[X_DALPHA] = dda
    dx[X_DBETA] = ddb
    if mu > 0.0:
        dx[X_PHI_A] = dphi_a
        dx[X_PHI_B] = dphi_b
        inv_jf = 1.0 / jf
        dx[X_DPHI_A] = -dda - f_a * inv_jf
        dx[X_DPHI_B] = -ddb - f_b * inv_jf
    else:
        dx[X_PHI_A] = 0.0
        dx[X_PHI_B] = 0.0
        dx[X_DPHI_A] = 0.0
        dx[X_DPHI_B] = 0.0

    # axial slide
    if p[P.E_AXIAL] > 0.0:
        p_low = min(pg_a, min(pg_b, pg_c))
        r_rest = p[P.AX_GAIN] * (p_low - p[P.AX_PREF])
        contact = 0.0
        if on_tray > 0.0:
            contact = contact_force(a, b, rad, p)
        ddr = (
            jc_coef * rad * (db * db + cb * cb * da * da)
            + grav * g_ax
            - p[P.AX_K] * (r - r_rest)
            - p[P.AX_C] * dr
            - contact
        ) / (big_m + load)
        dx[X_R] = dr
        dx[X_DR] = ddr
    else:
        dx[X_R] = 0.0
        dx[X_DR] = 0.0

    # chambers and valve spools
    for i in range(3):
        if p[P.E_PNEU] > 0.0:
            if p[P.E_VOL] > 0.0:
                ca_i, cb_i = p[P.LEV_A + i], p[P.LEV_B + i]
                vol = p[P.V0] + p[P.ETA] * (ca_i * a + cb_i * b) + p[P.A_AX] * r
                dvol = p[P.ETA] * (ca_i * da + cb_i * db) + p[P.A_AX] * dr
            else:
                vol = p[P.V0]
                dvol = 0.0
            o = spool_opening(x[X_SPOOL + i], p[P.SP_DB])
            pi = x[X_P + i]
            m_in = 0.0
            m_out = 0.0
            bc, ib, xl, ls = p[P.BCRIT], c[C_INV_1MB], p[P.PR_LAM], c[C_LAM_SLOPE]
            if o > 0.0:
                m_in = mass_flow_k(o * c[C_FLOW], p_supply, pi, bc, ib, xl, ls)
            elif o < 0.0:
                m_out = mass_flow_k(-o * c[C_FLOW], pi, p[P.PATM], bc, ib, xl, ls)
            if p[P.LEAK_CH] == i:
                m_out += mass_flow_k(c[C_LEAK], pi, p[P.PATM], bc, ib, xl, ls)
            dx[X_P + i] = chamber_rate(
                pi, vol, dvol, m_in, m_out, p[P.TEMP], p[P.K_IN], p[P.K_OUT], p[P.K_VOL]
            )
            w = p[P.SP_W]
            dx[X_SPOOL + i] = x[X_DSPOOL + i]
            dx[X_DSPOOL + i] = (
                w * w * (u[i] - x[X_SPOOL + i]) - 2.0 * p[P.SP_Z] * w * x[X_DSPOOL + i]
            )
        else:
            dx[X_P + i] = 0.0
            dx[X_SPOOL + i] = 0.0
            dx[X_DSPOOL + i] = 0.0

    dx[X_PVAC] = (vac_target - x[X_PVAC]) / vac_tau


@nb.njit(cache=True, error_model="numpy")
def angular_offset(a: float, b: float, p: NDArray[np.float64]) -> float:
    """Angle between the link direction and the object's direction [rad]."""
    oa, ob = p[P.OBJ_A], p[P.OBJ_B]
    n0 = math.sin(b) * math.sin(ob)
    n1 = (math.cos(b) * math.sin(a)) * (math.cos(ob) * math.sin(oa))
    n2 = (math.cos(b) * math.cos(a)) * (math.cos(ob) * math.cos(oa))
    c = min(1.0, max(-1.0, n0 + n1 + n2))
    return math.acos(c)


@nb.njit(cache=True, error_model="numpy")
def contact_force(a: float, b: float, rad: float, p: NDArray[np.float64]) -> float:
    """Axial contact force of the cup pressing on the object's face [N] (0 if apart)."""
    pen = rad - p[P.OBJ_R]
    if pen <= 0.0:
        return 0.0
    if angular_offset(a, b, p) * rad > p[P.OBJ_HALF]:
        return 0.0
    return p[P.K_CONTACT] * pen
