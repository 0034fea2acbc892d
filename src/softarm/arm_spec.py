r"""The physical description shared by the stack and the twin: bellows, gravity, pressure units.

Base frame (paper Fig. 2): :math:`e_z` is the link direction at :math:`\alpha = \beta = 0`,
:math:`e_x` is up in the paper's mounting and :math:`e_y` completes a right-handed frame. With
the paper's extrinsic Euler angles the link direction is

.. math:: n(\alpha, \beta) = (\sin\beta,\ -\cos\beta\sin\alpha,\ \cos\beta\cos\alpha).

**Bellows.** Bellows :math:`i` sits at the angle :math:`\varphi_i` around the joint axis, at the
direction :math:`\cos\varphi_i\, e_x + \sin\varphi_i\, e_y` (from :math:`e_x` towards
:math:`e_y`). Inflating it tilts the link away from it: its torque on :math:`(\alpha, \beta)` per
unit gauge pressure is :math:`\eta\, c_i` with the lever direction

.. math:: c_i = (\sin\varphi_i,\ -\cos\varphi_i).

The paper's placement :math:`(0°, 120°, 240°)` gives :math:`c_A = (0, -1)`,
:math:`c_B = (\sqrt3/2, 1/2)`, :math:`c_C = (-\sqrt3/2, 1/2)`, i.e. its eqs. (6)-(7).

**Gravity.** ``orientation`` states the direction :math:`\hat g` of gravity in the base frame, by
name or as a vector. The potential of the link (centre of mass at R/2) and the load (at R) is
:math:`V = -(M/2 + m)\, g R\, (n \cdot \hat g)`, so gravity's generalised torques are
:math:`Q_q = (M/2 + m)\, g R\, (\partial n/\partial q \cdot \hat g)`.

=================  ==================  ==========================================================
name               :math:`\hat g`      what gravity loads
=================  ==================  ==========================================================
``upright``        :math:`-e_x`        β: :math:`Q_\beta = -(M/2+m) g R \cos\beta`; α none (paper)
``hanging``        :math:`+e_x`        the paper's arm upside down: β with the opposite sign,
                                       :math:`Q_\beta = +(M/2+m) g R \cos\beta`; α none
``lying``          :math:`+e_y`        on its side: α, :math:`Q_\alpha = -(M/2+m) g R
                                       \cos\alpha\cos\beta`; β only through
                                       :math:`Q_\beta = (M/2+m) g R \sin\alpha\sin\beta`
                                       (none at α = 0)
``pointing_down``  :math:`+e_z`        the link hangs along gravity: a restoring torque on both
                                       axes, none at α = β = 0
``pointing_up``    :math:`-e_z`        the link stands against gravity: destabilising on both
                                       axes, none at α = β = 0
=================  ==================  ==========================================================

**Pressure units.** The user may write pressures in bar, kPa or psi; internally every pressure
is in bar.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

#: The paper's placement of bellows A, B, C [deg] (Fig. 2).
PAPER_ANGLES_DEG: tuple[float, float, float] = (0.0, 120.0, 240.0)

#: Gravity direction of each named orientation, unit vectors in the base frame.
ORIENTATIONS: dict[str, tuple[float, float, float]] = {
    "upright": (-1.0, 0.0, 0.0),
    "hanging": (1.0, 0.0, 0.0),
    "lying": (0.0, 1.0, 0.0),
    "pointing_down": (0.0, 0.0, 1.0),
    "pointing_up": (0.0, 0.0, -1.0),
}
UPRIGHT = ORIENTATIONS["upright"]

#: Units per bar of each accepted input pressure unit (1 psi = 6894.757293168 Pa, NIST).
PRESSURE_UNITS: dict[str, float] = {"bar": 1.0, "kPa": 100.0, "psi": 1e5 / 6894.757293168361}

# sin/cos values that the paper's angles hit exactly (snapped so that 120° gives √3/2, 1/2)
_EXACT = (0.0, 0.5, math.sqrt(3.0) / 2.0, 1.0)


def _snap(x: float) -> float:
    for v in _EXACT:
        if abs(abs(x) - v) < 1e-13:
            return math.copysign(v, x) if v else 0.0
    return x


def check_bellows_angles(angles_deg: Sequence[float]) -> tuple[float, float, float]:
    """Validate three bellows angles [deg] and return them as a tuple.

    The Delta Representation is a bijection exactly when the three lever directions positively
    span the plane, i.e. when every circular gap between neighbouring bellows is below 180°.
    Otherwise all three bellows lie in one closed half-plane and no pressures >= 0 produce a
    torque pointing into the other half (coincident bellows are a special case).

    Raises
    ------
    ValueError
        Not three finite numbers, or a degenerate placement (naming the largest gap).
    """
    vals = tuple(float(a) for a in angles_deg)
    if len(vals) != 3 or not all(math.isfinite(a) for a in vals):
        raise ValueError(f"bellows angles must be three finite numbers [deg], got {angles_deg!r}")
    s = sorted(a % 360.0 for a in vals)
    gaps = [s[1] - s[0], s[2] - s[1], 360.0 - s[2] + s[0]]
    if max(gaps) >= 180.0 - 1e-9:
        raise ValueError(
            f"bellows angles {list(vals)} deg are degenerate: a gap of {max(gaps):.4g} deg "
            "between neighbouring bellows (every gap must be < 180 deg); all three lie in one "
            "half-plane, so some torque directions cannot be produced and the Delta "
            "Representation is not a bijection"
        )
    return vals[0], vals[1], vals[2]


def lever_directions(angles_deg: Sequence[float]) -> NDArray[np.float64]:
    """Lever directions :math:`c_i = (\\sin\\varphi_i, -\\cos\\varphi_i)` as columns, shape (2, 3).

    Values within 1e-13 of 0, 1/2, √3/2 or 1 are snapped to them, so that the paper's angles give
    exactly the coefficients of its eqs. (6)-(7).
    """
    phis = [math.radians(a) for a in check_bellows_angles(angles_deg)]
    rows = [[_snap(math.sin(p)) for p in phis], [_snap(-math.cos(p)) for p in phis]]
    return np.array(rows, dtype=float)


def balance_weights(levers: NDArray[np.float64]) -> NDArray[np.float64]:
    """The positive pressure pattern n with Σ n_i c_i = 0, normalised to a largest entry of 1 [-].

    :math:`n_i \\propto c_j \\times c_k` for (i, j, k) cyclic, i.e.
    :math:`n_i \\propto \\sin(\\varphi_k - \\varphi_j)`; (1, 1, 1) for the paper's placement.
    Pressures p̄·n/min(n) produce no net bellows torque.
    """
    c = levers
    n = np.array([c[0, j] * c[1, k] - c[1, j] * c[0, k] for j, k in ((1, 2), (2, 0), (0, 1))])
    return n / float(n[np.argmax(np.abs(n))])


def check_geometry_keys(
    bellows_angles_deg: Sequence[float], orientation: str | Sequence[float], section: str
) -> None:
    """Validate a section's ``bellows_angles_deg`` and ``orientation``, naming the key.

    Raises
    ------
    ValueError
        ``<section>.<key>: <reason>`` for the first invalid key.
    """
    checks = (
        ("bellows_angles_deg", lambda: check_bellows_angles(bellows_angles_deg)),
        ("orientation", lambda: gravity_direction(orientation)),
    )
    for key, check in checks:
        try:
            check()
        except ValueError as exc:
            raise ValueError(f"{section}.{key}: {exc}") from None


def gravity_direction(orientation: str | Sequence[float]) -> tuple[float, float, float]:
    """Unit gravity direction in the base frame from a preset name or a vector.

    Raises
    ------
    ValueError
        Unknown name, not three finite numbers, or a zero vector.
    """
    if isinstance(orientation, str):
        if orientation not in ORIENTATIONS:
            raise ValueError(
                f"orientation {orientation!r} unknown; use one of {sorted(ORIENTATIONS)} "
                "or a gravity vector [x, y, z] in the base frame"
            )
        return ORIENTATIONS[orientation]
    v = [float(x) for x in orientation]
    norm = math.sqrt(sum(x * x for x in v)) if len(v) == 3 else math.nan
    if not (math.isfinite(norm) and norm > 0):
        raise ValueError(
            f"orientation vector must be three finite numbers, not all zero, got {orientation!r}"
        )
    if abs(norm - 1.0) < 1e-12:  # already unit: keep the user's numbers exactly
        return v[0], v[1], v[2]
    return v[0] / norm, v[1] / norm, v[2] / norm


def gravity_torque_factors(
    alpha_rad: float, beta_rad: float, g_dir: Sequence[float]
) -> tuple[float, float]:
    """Gravity's torque factors :math:`\\partial n/\\partial q \\cdot \\hat g` for q = α, β [-].

    Times :math:`(M/2 + m) g R` these are gravity's torques on (α, β) [N·m]; for ``upright``
    they are exactly (0, −cos β).
    """
    gx, gy, gz = g_dir
    sa, ca = math.sin(alpha_rad), math.cos(alpha_rad)
    sb, cb = math.sin(beta_rad), math.cos(beta_rad)
    f_alpha = -cb * (ca * gy + sa * gz)
    f_beta = cb * gx + sb * (sa * gy - ca * gz)
    return f_alpha + 0.0, f_beta + 0.0


def to_bar(value: float, unit: str) -> float:
    """Convert a pressure from ``unit`` (bar, kPa or psi) to bar.

    Raises
    ------
    ValueError
        Unknown unit.
    """
    if unit not in PRESSURE_UNITS:
        raise ValueError(f"pressure unit {unit!r} unknown; use one of {list(PRESSURE_UNITS)}")
    return float(value) / PRESSURE_UNITS[unit]
