r"""From a motion-capture rigid body's pose to the arm's spherical coordinates (α, β, R).

Frames (all right-handed):

* **capture frame** ``c``: the motion-capture system's world frame (Vicon, OptiTrack, Qualisys
  each have their own; often z up);
* **arm frame** ``a``: origin at the joint centre (the pivot), ``e_x`` up (against gravity),
  ``e_z`` along the link at rest (α = β = 0), as in the paper's Fig. 2 and the twin;
* **body frame** ``b``: the rigid body's frame as the capture system reports it;
* **link frame** ``l``: fixed to the link, ``e_z`` along it from the pivot to the tip.

The link direction is, with extrinsic rotations about the arm's axes (β about ``e_y`` first,
then α about ``e_x``, the twin's convention in ``softarm.twin.mechanics``):

.. math::

    n = R_x(\alpha) R_y(\beta)\, e_z = (\sin\beta,\; -\cos\beta\sin\alpha,\;
        \cos\beta\cos\alpha),\qquad \text{tip} = R\, n .

Calibration (:class:`BaseFrame`): the joint centre ``c_c`` [m, capture frame], the arm's axes
in the capture frame ``q_ca`` (unit quaternion, rotation arm → capture), the link frame in the
body frame ``q_bl`` (link → body) and the tip's position in the body frame ``t_b`` [m].

Inverse map of a pose ``(p_c, q_cb)``: the link's rotation in the arm frame is
:math:`R_{al} = R_{ca}^T R_{cb} R_{bl}`; the angles come from its axis
:math:`n_q = R_{al} e_z`: :math:`\beta = \arcsin n_{q,x}`,
:math:`\alpha = \operatorname{atan2}(-n_{q,y}, n_{q,z})`; the radius from the tip's position
:math:`t_a = R_{ca}^T (p_c + R_{cb} t_b - c_c)`, :math:`R = \lVert t_a \rVert`. A pose whose
two directions :math:`n_q` and :math:`t_a / R` differ by more than ``max_axis_error_deg`` (a
wrong calibration or a swapped body) or whose radius is more than ``radius_tolerance_m`` from
the arm description's R0 is invalid, as are non-finite values and quaternions far from unit
norm (what some systems report for an occluded body).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # (w, x, y, z)
QUAT_NORM_TOL = 1e-3


class BaseFrame(BaseModel):
    """The capture calibration of the arm (see the module docstring); lengths in m."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    centre_m: Vec3 = Field((0.0, 0.0, 0.0), description="joint centre, capture frame [m]")
    axes_quat: Quat = Field((1.0, 0.0, 0.0, 0.0), description="arm axes in capture frame (w,x,y,z)")
    body_quat: Quat = Field((1.0, 0.0, 0.0, 0.0), description="link frame in body frame (w,x,y,z)")
    tip_offset_m: Vec3 = Field((0.0, 0.0, 0.0), description="tip in the body frame [m]")
    max_axis_error_deg: float = Field(
        5.0, gt=0, le=180, description="orientation vs. position direction: invalid above"
    )
    radius_tolerance_m: float = Field(0.05, gt=0, le=1, description="|R − R0| above: invalid")


def quat_matrix(q: Quat | NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix of the unit quaternion ``q = (w, x, y, z)``.

    Raises
    ------
    ValueError
        If ``q`` is not finite or its norm differs from 1 by more than ``QUAT_NORM_TOL``.
    """
    w, x, y, z = (float(v) for v in q)
    nrm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(nrm) or abs(nrm - 1.0) > QUAT_NORM_TOL:
        raise ValueError(f"quaternion {tuple(q)} is not a unit quaternion")
    w, x, y, z = w / nrm, x / nrm, y / nrm, z / nrm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_quat(m: NDArray[np.float64]) -> Quat:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (w ≥ 0)."""
    t = np.trace(m)
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i], v[j], v[k] = 0.25 * s, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
        q = ((m[k, j] - m[j, k]) / s, v[0], v[1], v[2])
    w, x, y, z = (float(c) for c in q)
    return (w, x, y, z) if w >= 0 else (-w, -x, -y, -z)


def link_rotation(alpha: float, beta: float) -> NDArray[np.float64]:
    """:math:`R_x(\\alpha) R_y(\\beta)`: the link frame in the arm frame."""
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    return rx @ ry


@dataclass(frozen=True)
class Spherical:
    """Joint angles α, β [rad], radius R [m] and whether the pose was valid (else NaN)."""

    alpha_rad: float
    beta_rad: float
    radius_m: float
    ok: bool
    why: str = ""


INVALID = Spherical(math.nan, math.nan, math.nan, False, "no pose")


def pose_of(alpha: float, beta: float, radius_m: float, base: BaseFrame) -> tuple[Vec3, Quat]:
    """Forward map: the body pose ``(p_c, q_cb)`` the capture system reports for the arm at
    (α, β, R) under calibration ``base``."""
    r_ca, r_bl = quat_matrix(base.axes_quat), quat_matrix(base.body_quat)
    r_al = link_rotation(alpha, beta)
    r_cb = r_ca @ r_al @ r_bl.T
    tip_a = radius_m * r_al[:, 2]
    p = np.asarray(base.centre_m) + r_ca @ tip_a - r_cb @ np.asarray(base.tip_offset_m)
    return (float(p[0]), float(p[1]), float(p[2])), matrix_quat(r_cb)


def spherical_of(position: object, quat: object, base: BaseFrame, r0_m: float) -> Spherical:
    """Inverse map of a reported pose (see the module docstring); never raises.

    Parameters
    ----------
    position : array-like of 3
        Body position [m] in the capture frame.
    quat : array-like of 4
        Body orientation ``(w, x, y, z)`` in the capture frame.
    base : BaseFrame
        Calibration.
    r0_m : float
        The arm description's radius R0 [m] (``arm.radius_m``), for the plausibility check.
    """
    try:
        p = np.asarray(position, dtype=float).reshape(3)
        r_cb = quat_matrix(np.asarray(quat, dtype=float).reshape(4))
    except (TypeError, ValueError):
        return Spherical(math.nan, math.nan, math.nan, False, "pose not finite or not unit")
    if not np.all(np.isfinite(p)):
        return Spherical(math.nan, math.nan, math.nan, False, "position not finite")
    r_ca = quat_matrix(base.axes_quat)
    n_q = (r_ca.T @ r_cb @ quat_matrix(base.body_quat))[:, 2]
    tip = r_ca.T @ (p + r_cb @ np.asarray(base.tip_offset_m) - np.asarray(base.centre_m))
    radius = float(np.linalg.norm(tip))
    beta = math.asin(max(-1.0, min(1.0, float(n_q[0]))))
    alpha = math.atan2(-float(n_q[1]), float(n_q[2]))
    if abs(radius - r0_m) > base.radius_tolerance_m:
        return Spherical(alpha, beta, radius, False, f"radius {radius:.4f} m far from R0")
    cos_err = float(np.dot(n_q, tip / radius))
    if cos_err < math.cos(math.radians(base.max_axis_error_deg)):
        return Spherical(alpha, beta, radius, False, "orientation and position disagree")
    return Spherical(alpha, beta, radius, True)
