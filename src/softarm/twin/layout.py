"""Index layout of the twin's packed arrays (numba works on flat float64 arrays).

Continuous state ``x`` (integrated by RK4), discrete state ``d`` (updated once per tick),
packed parameters ``p``, and the per-outer-step measurement and truth vectors. Names only; the
meaning and units of each entry are stated beside it.
"""

from __future__ import annotations

# --- continuous state x ---------------------------------------------------------------------
X_ALPHA, X_BETA, X_DALPHA, X_DBETA = 0, 1, 2, 3  # rad, rad, rad/s, rad/s
X_R, X_DR = 4, 5  # axial extension r = R - R0 [m], [m/s]
X_P = 6  # 6, 7, 8: chamber pressures A, B, C [Pa absolute]
X_SPOOL = 9  # 9, 10, 11: spool positions [-1, 1]
X_DSPOOL = 12  # 12, 13, 14: spool velocities [1/s]
X_ZA = 15  # 15, 16: Prony branch torques, alpha [N·m]
X_ZB = 17  # 17, 18: Prony branch torques, beta [N·m]
X_PHI_A, X_PHI_B, X_DPHI_A, X_DPHI_B = 19, 20, 21, 22  # flexible mode [rad], [rad/s]
X_PVAC = 23  # suction-cup pressure [Pa gauge]
NX = 24

# --- discrete state d -------------------------------------------------------------------------
D_ATTACHED = 0  # 1 when the load moves with the link
D_SEALED = 1  # 1 when the cup is sealed on the object
D_LOAD = 2  # load mass when attached [kg]
D_VAC_CMD = 3  # 0 off, 1 vacuum, 2 eject
D_TN_A, D_TN_B = 4, 5  # band-limited torque noise [N·m]
D_COLLISION = 6  # 1 once the held object hit the tray
D_TRIPPED = 7  # 1 once the valve board vented on over-pressure (latched)
D_FRAME = 8  # motion-capture frame counter
D_ON_TRAY = 9  # 1 while the object still sits on the tray
D_RELEASED = 10  # 1 once the object left the cup
D_REL_POS = 11  # 11, 12, 13: tip position at release [m] (x up, y, z forward)
D_REL_VEL = 14  # 14, 15, 16: object velocity at release [m/s]
D_REL_TICK = 17
D_SEAL_TICK = 18
D_PMAX = 19  # largest true gauge pressure seen [Pa]
D_CONTACT = 20  # axial contact force with the object [N]
D_LOST = 21  # 1 if the load dropped while the vacuum was commanded on
D_SAT = 22  # count of ticks with a saturated valve command
D_MOUNTED = 23  # 1 when the load is fixed to the link (no gripper involved)
D_REJECTED = 24  # pressure samples rejected by the valve board (non-finite)
D_SEALED_ONCE = 25  # 1 once the cup sealed during this trial
ND = 26

# --- motion-capture ring buffer (rows) --------------------------------------------------------
RING = 16
R_TICK, R_ALPHA, R_BETA, R_VALID, R_FRAME = 0, 1, 2, 3, 4
R_RADIUS = 5  # |measured tip vector| = R [m] (NaN on a dropout)
NR = 6

# --- measurement vector (what real hardware offers) --------------------------------------------
M_TICK, M_FRAME, M_CAPTURE_TICK, M_ALPHA, M_BETA, M_VALID = 0, 1, 2, 3, 4, 5
M_P = 6  # 6, 7, 8: measured pressures [bar gauge]
M_PVAC = 9  # measured cup pressure [bar gauge]
M_TRIPPED = 10
M_SAT = 11  # valve-saturation ticks in the last step
M_U = 12  # 12, 13, 14: mean valve command over the last step (valve-board telemetry)
M_RADIUS = 15  # measured radius R of the newest frame [m] (NaN: none or invalid)
NM = 16

# --- truth vector (ground truth; never fed to the controller) ----------------------------------
T_ALPHA, T_BETA, T_DALPHA, T_DBETA, T_R = 0, 1, 2, 3, 4
T_P = 5  # 5, 6, 7: true pressures [bar gauge]
T_PVAC, T_ATTACHED, T_SEALED, T_COLLISION = 8, 9, 10, 11
T_TIP_ALPHA, T_TIP_BETA = 12, 13  # link angle + flexible mode [rad]
T_LOAD = 14
NT = 15

# --- per-tick log channels --------------------------------------------------------------------
L_SP = 0  # 0, 1, 2: clamped setpoints [bar gauge]
L_PMEAS = 3  # 3, 4, 5: measured pressures [bar gauge]
L_PTRUE = 6  # 6, 7, 8: true pressures [bar gauge]
L_U = 9  # 9, 10, 11: valve commands
L_ALPHA, L_BETA = 12, 13  # true angles [rad]
NL = 14
