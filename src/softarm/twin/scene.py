"""Physical success judgement of a pick-and-place trial, from the twin's ground truth.

A trial succeeds when the cup sealed on the object at the pick, the held object never touched
the tray, it was not lost in transit, and after release its ballistic flight lands inside the
box opening. This is ground truth: only the simulation side and tests use it, the stack never.

Box: its opening is a horizontal square of half-width ``box_halfwidth_m`` centred below the tip
position at the place pose (radius R0), ``box_drop_m`` below it. Flight from the release
position p0 with velocity v0 under gravity along −e_x:
x(t) = x0 + v_x t − g t²/2 reaches the opening plane x_b at
t* = (v_x + sqrt(v_x² + 2 g (x0 − x_b))) / g, landing at (y0 + v_y t*, z0 + v_z t*). The object
(half-size 20 mm) must land fully inside the opening.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softarm.twin import layout as Ly
from softarm.twin.params import TwinParams

OBJECT_HALF_SIZE_M = 0.02

CAUSES = ("no_seal", "lost_load", "tray_collision", "not_released", "missed_box")


@dataclass(frozen=True)
class Outcome:
    """Result of one trial: success and, if not, the first cause found (in ``CAUSES`` order)."""

    success: bool
    cause: str | None
    landing_offset_m: tuple[float, float] | None = None


def box_centre(params: TwinParams) -> NDArray[np.float64]:
    """Centre of the box opening [m] (x up, y, z)."""
    s, m = params.scene, params.mechanics
    a, b = math.radians(s.place_alpha_deg), math.radians(s.place_beta_deg)
    r = m.radius_m
    return np.array(
        [
            r * math.sin(b) - s.box_drop_m,
            -r * math.cos(b) * math.sin(a),
            r * math.cos(b) * math.cos(a),
        ]
    )


def landing_point(
    pos: NDArray[np.float64], vel: NDArray[np.float64], plane_x: float, g: float
) -> NDArray[np.float64] | None:
    """Where a point released at ``pos`` with ``vel`` crosses the plane x = ``plane_x`` going
    down (None if it never gets there)."""
    drop = pos[0] - plane_x
    disc = vel[0] ** 2 + 2.0 * g * drop
    if g <= 0 or disc < 0:
        return None
    t = (vel[0] + math.sqrt(disc)) / g
    if t < 0:
        return None
    return np.array([plane_x, pos[1] + vel[1] * t, pos[2] + vel[2] * t])


def judge(d: NDArray[np.float64], params: TwinParams, sealed_once: bool) -> Outcome:
    """Judge a finished trial from the twin's discrete state ``d`` (see :mod:`layout`).

    ``sealed_once`` says whether the cup sealed at any time during the trial (the caller
    tracks it, since the seal ends at release).
    """
    if not sealed_once:
        return Outcome(False, "no_seal")
    if d[Ly.D_LOST] > 0:
        return Outcome(False, "lost_load")
    if d[Ly.D_COLLISION] > 0:
        return Outcome(False, "tray_collision")
    if d[Ly.D_RELEASED] == 0:
        return Outcome(False, "not_released")
    pos = d[Ly.D_REL_POS : Ly.D_REL_POS + 3]
    vel = d[Ly.D_REL_VEL : Ly.D_REL_VEL + 3]
    centre = box_centre(params)
    land = landing_point(pos, vel, float(centre[0]), params.mechanics.gravity_m_s2)
    if land is None:
        return Outcome(False, "missed_box")
    off = (float(land[1] - centre[1]), float(land[2] - centre[2]))
    inner = params.scene.box_halfwidth_m - OBJECT_HALF_SIZE_M
    inside = abs(off[0]) <= inner and abs(off[1]) <= inner
    return Outcome(inside, None if inside else "missed_box", off)
