"""Indices into the packed parameter vector (see :mod:`softarm.twin.packing`)."""

M = 0
R0 = 1
AX_GAIN = 2
AX_PREF = 3
AX_K = 4
AX_C = 5
G = 6
QLIM = 7
KLIM = 8
CLIM = 9
KM = 10
KAPPA = 11
C3 = 12
DAMP = 13
PK1 = 14
PT1 = 15
PK2 = 16
PT2 = 17
FLEX_K = 18
FLEX_C = 19
FLEX_MU = 20
ETA = 21
ETA_SHRINK = 22
V0 = 23
A_AX = 24
PSUP = 25
PATM = 26
TEMP = 27
CSON = 28
BCRIT = 29
PR_LAM = 30
K_IN = 31
K_OUT = 32
K_VOL = 33
SP_W = 34
SP_Z = 35
SP_DB = 36
SENS_NOISE = 37
SENS_Q = 38
A_CUP = 39
PVAC = 40
TAU_VAC = 41
PV_OPEN = 42
PV_EJ = 43
TAU_EJ = 44
TAU_REL = 45
PV_RELEASE = 46
EJ_IMPULSE = 47
SEAL_LAT = 48
SEAL_TILT = 49
SEAL_F = 50
OBJ_MASS = 51
OBJ_A = 52
OBJ_B = 53
OBJ_R = 54
K_CONTACT = 55
SLOT_W = 56
TRAY_W = 57
RIM = 58
OBJ_HALF = 59
TN_SIGMA = 60
TN_A = 61
RIPPLE_AMP = 62
RIPPLE_W = 63
RIPPLE_PH = 64
ETA_FACTOR = 65
VAC_TAU_FACTOR = 66
EJ_FACTOR = 67
E_GRAV = 68
E_PNEU = 69
E_VOL = 70
E_KP = 71
E_CUBIC = 72
E_SHRINK = 73
E_VE = 74
E_FLEX = 75
E_AXIAL = 76
E_LIM = 77
E_SNOISE = 78
E_DAMP = 79
MOCAP_EVERY = 80
MOCAP_LAT = 81
MARKER_NOISE = 82
DROP_P = 83
E_MNOISE = 84
E_MDROP = 85
NSUB = 86
H = 87
PMAX = 88
PTRIP = 89
LEAK_C = 90
LEAK_CH = 91
SAT_CH = 92
SAT_U = 93
SAT_T0 = 94
SAT_T1 = 95
PNAN_CH = 96
PNAN_T0 = 97
PNAN_T1 = 98
# bellows geometry and gravity direction (softarm.arm_spec)
BELLOWS_PAPER = 99  # 1: the paper's 120° placement, eqs. 6-7 evaluated as written
LEV_A = 100  # 100-102: α component of the lever directions c_A, c_B, c_C
LEV_B = 103  # 103-105: β component
GRAV_UPRIGHT = 106  # 1: gravity along -e_x (the paper), evaluated as written
GDIR = 107  # 107-109: unit gravity direction in the base frame
NP = 110

NAMES: tuple[str, ...] = (
    "M",
    "R0",
    "AX_GAIN",
    "AX_PREF",
    "AX_K",
    "AX_C",
    "G",
    "QLIM",
    "KLIM",
    "CLIM",
    "KM",
    "KAPPA",
    "C3",
    "DAMP",
    "PK1",
    "PT1",
    "PK2",
    "PT2",
    "FLEX_K",
    "FLEX_C",
    "FLEX_MU",
    "ETA",
    "ETA_SHRINK",
    "V0",
    "A_AX",
    "PSUP",
    "PATM",
    "TEMP",
    "CSON",
    "BCRIT",
    "PR_LAM",
    "K_IN",
    "K_OUT",
    "K_VOL",
    "SP_W",
    "SP_Z",
    "SP_DB",
    "SENS_NOISE",
    "SENS_Q",
    "A_CUP",
    "PVAC",
    "TAU_VAC",
    "PV_OPEN",
    "PV_EJ",
    "TAU_EJ",
    "TAU_REL",
    "PV_RELEASE",
    "EJ_IMPULSE",
    "SEAL_LAT",
    "SEAL_TILT",
    "SEAL_F",
    "OBJ_MASS",
    "OBJ_A",
    "OBJ_B",
    "OBJ_R",
    "K_CONTACT",
    "SLOT_W",
    "TRAY_W",
    "RIM",
    "OBJ_HALF",
    "TN_SIGMA",
    "TN_A",
    "RIPPLE_AMP",
    "RIPPLE_W",
    "RIPPLE_PH",
    "ETA_FACTOR",
    "VAC_TAU_FACTOR",
    "EJ_FACTOR",
    "E_GRAV",
    "E_PNEU",
    "E_VOL",
    "E_KP",
    "E_CUBIC",
    "E_SHRINK",
    "E_VE",
    "E_FLEX",
    "E_AXIAL",
    "E_LIM",
    "E_SNOISE",
    "E_DAMP",
    "MOCAP_EVERY",
    "MOCAP_LAT",
    "MARKER_NOISE",
    "DROP_P",
    "E_MNOISE",
    "E_MDROP",
    "NSUB",
    "H",
    "PMAX",
    "PTRIP",
    "LEAK_C",
    "LEAK_CH",
    "SAT_CH",
    "SAT_U",
    "SAT_T0",
    "SAT_T1",
    "PNAN_CH",
    "PNAN_T0",
    "PNAN_T1",
    "BELLOWS_PAPER",
    "LEV_A0",
    "LEV_A1",
    "LEV_A2",
    "LEV_B0",
    "LEV_B1",
    "LEV_B2",
    "GRAV_UPRIGHT",
    "GDIR_X",
    "GDIR_Y",
    "GDIR_Z",
)
