r"""The ejection pose scheduled on the believed object mass (a light object must not overshoot).

The ejector gives the object the impulse :math:`I` [N·s] along the cup's axis (radially out of
the sphere), so it leaves with :math:`\Delta v = I/m` on top of the tip's own velocity: a 50 g
object leaves four times faster than a 200 g one and, released horizontally at the place pose,
flies past the box. The stack's ballistic model of its flight (its own beliefs:
``pick_and_place.eject_impulse_ns``, ``box_drop_m``, the model's R0 and g; nothing of the twin):
release at the tip :math:`p = R_0 (\sin\beta, -\cos\beta\sin\alpha, \cos\beta\cos\alpha)` (x up)
with :math:`v = \Delta v\, p/R_0`, landing on the box opening's plane
:math:`x_b = R_0 \sin\beta_{place} - h` at :math:`t^* = (v_x + \sqrt{v_x^2 + 2 g (p_x - x_b)})/g`.

The schedule picks the pose offset (δα, δβ) on a grid (δβ ∈ [−δβ_max, 0]: tilting the cup down
lowers the release, shortens the flight and points part of Δv down; δα ∈ ±``max_dalpha_deg``:
moves the landing along the opening's diagonal) minimising the worst landing offset
:math:`\max(|y|, |z|)` from the box centre over impulses :math:`I (1 + s\,\sigma_I)`,
s ∈ {−1.5, 0, 1.5} (the ejector's spread): the smallest tilt that keeps it within a target
(``pick_and_place.eject_landing_target_m``, 20 mm: two thirds of the opening's 30 mm
allowance), else the best one. δβ_max keeps the object's bottom
``clearance_m`` above the box's rim:
:math:`R_0 \sin\delta\beta_{max} = h - h_{obj} - clearance`, with :math:`h_{obj}` the object's
extent below the cup (``object_half_m``, from ``pick_and_place.object_half_size_m``).

Where that bound saturates (a light object), the release goes lower *over the opening*: the rim
only matters where the object can meet it, and with the box's half-width w
(``box_halfwidth_m``, ``pick_and_place.box_halfwidth_m``; None: unknown, no such pose) a pose
whose object lies inside the opening with ``clearance_m`` to every wall,
:math:`\max(|p_y - c_y|, |p_z - c_z|) + h_{obj} + clearance \le w` (p the tip, c the opening's
centre), may tilt on down to :math:`\delta\beta_{in}`, the object's bottom on the opening's
plane, :math:`R_0 \sin\delta\beta_{in} = h - h_{obj}` (the object does not enter the box: the
flight the model computes starts above the opening). The grid continues from δβ_max to
δβ_in and takes the best pose there (the smallest worst landing: below the rim bound the depth
costs only the descent, and the margin it leaves is what keeps a light object whose mass is
overestimated, hence planned for a shorter flight, in the box). The carry keeps the rim
bound; the part below it is a descent over the place dwell, when the object is already over the
opening (:class:`softarm.tasks.eject_swing.ReleasePlan`). Where even that is not enough,
:mod:`softarm.tasks.eject_swing` can add a downward swing through the release (opt-in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class EjectModel:
    """The stack's beliefs about the ejection (``pick_and_place``) and the arm (R0, g)."""

    impulse_ns: float
    impulse_rel_spread: float
    box_drop_m: float
    clearance_m: float
    max_dalpha_deg: float
    radius_m: float
    gravity_m_s2: float
    place_alpha_deg: float
    place_beta_deg: float
    object_half_m: float = 0.02
    target_m: float = 0.02
    swing_min_s: float | None = None
    box_halfwidth_m: float | None = None


def _unit(a: float, b: float) -> Array:
    """The tip direction at (α, β) [rad] (x up): (sin β, −cos β sin α, cos β cos α)."""
    return np.array([math.sin(b), -math.cos(b) * math.sin(a), math.cos(b) * math.cos(a)])


def _flight(em: EjectModel, pos: Array, vel: Array) -> tuple[float, float]:
    """Landing offset (y, z) [m] from the box centre of a release at ``pos`` with ``vel``."""
    g = em.gravity_m_s2
    a0, b0 = math.radians(em.place_alpha_deg), math.radians(em.place_beta_deg)
    plane = em.radius_m * math.sin(b0) - em.box_drop_m
    disc = vel[0] ** 2 + 2.0 * g * (pos[0] - plane)
    t = (vel[0] + math.sqrt(max(disc, 0.0))) / g
    centre = em.radius_m * _unit(a0, b0)
    land = pos + vel * t
    return float(land[1] - centre[1]), float(land[2] - centre[2])


def landing_offset(
    em: EjectModel, mass_kg: float, dalpha_rad: float, dbeta_rad: float, impulse_ns: float
) -> tuple[float, float]:
    """Predicted landing offset (y, z) [m] from the box centre for a release at the place pose
    + (δα, δβ), an object of ``mass_kg`` and the impulse ``impulse_ns`` (the tip at rest)."""
    a = math.radians(em.place_alpha_deg) + dalpha_rad
    b = math.radians(em.place_beta_deg) + dbeta_rad
    unit = _unit(a, b)
    return _flight(em, em.radius_m * unit, impulse_ns / max(mass_kg, 1e-3) * unit)


def measured_landing_offset(
    em: EjectModel,
    mass_kg: float,
    theta_rad: tuple[float, float],
    rate_rad_s: tuple[float, float],
    impulse_ns: float,
) -> tuple[float, float]:
    r"""Predicted landing offset (y, z) [m] of a release from a *measured* tip state: angles
    (α, β) [rad] and rates (α̇, β̇) [rad/s], the tip at :math:`p = R_0 n(\alpha, \beta)` moving
    with :math:`\dot p = R_0 (n_\alpha \dot\alpha + n_\beta \dot\beta)`, plus
    :math:`\Delta v = I/m` along n. With the rates 0 and the angles of the planned release pose
    it is :func:`landing_offset`."""
    a, b = theta_rad
    da, db = rate_rad_s
    unit = _unit(a, b)
    n_a = np.array([0.0, -math.cos(b) * math.cos(a), -math.cos(b) * math.sin(a)])
    n_b = np.array([math.cos(b), math.sin(b) * math.sin(a), -math.sin(b) * math.cos(a)])
    vel = em.radius_m * (n_a * da + n_b * db) + impulse_ns / max(mass_kg, 1e-3) * unit
    return _flight(em, em.radius_m * unit, vel)


def beta_bound_rad(em: EjectModel) -> float:
    r""":math:`\delta\beta_{max}` [rad]: :math:`R_0 \sin\delta\beta_{max} = h - h_{obj} -
    clearance` (module docstring), 0 if the box is too shallow."""
    sin_max = (em.box_drop_m - em.object_half_m - em.clearance_m) / em.radius_m
    return math.asin(min(max(sin_max, 0.0), 1.0))


def inner_bound_rad(em: EjectModel) -> float:
    r""":math:`\delta\beta_{in}` [rad]: :math:`R_0 \sin\delta\beta_{in} = h - h_{obj}`, the
    object's bottom on the opening's plane (module docstring); :func:`beta_bound_rad` when the
    box's half-width is unknown."""
    if em.box_halfwidth_m is None:
        return beta_bound_rad(em)
    sin_in = (em.box_drop_m - em.object_half_m) / em.radius_m
    return max(math.asin(min(max(sin_in, 0.0), 1.0)), beta_bound_rad(em))


def over_opening(em: EjectModel, dalpha_rad: float, dbeta_rad: float) -> bool:
    r"""Whether the object at the place pose + (δα, δβ) lies inside the box's opening with
    ``clearance_m`` to its walls: :math:`\max(|p_y - c_y|, |p_z - c_z|) + h_{obj} + clearance
    \le w` [m] (False when the half-width w is unknown)."""
    if em.box_halfwidth_m is None:
        return False
    a0, b0 = math.radians(em.place_alpha_deg), math.radians(em.place_beta_deg)
    off = em.radius_m * (_unit(a0 + dalpha_rad, b0 + dbeta_rad) - _unit(a0, b0))
    reach = max(abs(float(off[1])), abs(float(off[2]))) + em.object_half_m + em.clearance_m
    return reach <= em.box_halfwidth_m


def spread_impulses(em: EjectModel, mass_kg: float, sigma_kg: float = 0.0) -> list[float]:
    r"""The impulses [N·s] the schedule's worst case spans, :math:`I (1 + s\,\sigma_{rel})`,
    s ∈ {−1.5, 0, 1.5}, :math:`\sigma_{rel} = \sqrt{\sigma_I^2 + (\sigma_m/m)^2}`
    (positive ones only)."""
    rel = math.hypot(em.impulse_rel_spread, sigma_kg / max(mass_kg, 1e-3))
    return [i for s in (-1.5, 0.0, 1.5) if (i := em.impulse_ns * (1.0 + s * rel)) > 0]


def eject_offset(
    em: EjectModel,
    mass_kg: float,
    n_grid: int = 17,
    sigma_kg: float = 0.0,
    residual_m: tuple[float, float] = (0.0, 0.0),
    inner: bool = True,
) -> tuple[float, float]:
    r"""(δα, δβ) [rad] of the release pose for an object believed to weigh ``mass_kg``: the
    smallest tilt whose worst predicted landing offset is within ``em.target_m`` [m], (0, 0)
    (the paper's pose) if the nominal pose already is, else the best on the grid (module
    docstring). The rim's grid (δβ down to δβ_max) first; only if none of it is within the
    target and ``inner``, the best of it and of the poses over the opening down to δβ_in
    (:func:`over_opening`).

    ``sigma_kg`` (the estimate's σ) widens the impulse spread: Δv = I/m, so a relative mass
    error acts as an impulse error, :math:`\sigma_{rel} = \sqrt{\sigma_I^2 + (\sigma_m/m)^2}`.
    ``residual_m`` (y, z) [m] is added to every predicted landing: the landing error the
    ballistic model of a tip at rest misses, measured by the stack at this mass
    (:mod:`softarm.tasks.eject_landing`)."""
    target_m = em.target_m
    db_max = beta_bound_rad(em)
    da_max = math.radians(em.max_dalpha_deg)
    impulses = spread_impulses(em, mass_kg, sigma_kg)
    ry, rz = residual_m

    def worst(da: float, db: float) -> float:
        lands = [landing_offset(em, mass_kg, da, db, i) for i in impulses]
        return max(max(abs(y + ry), abs(z + rz)) for y, z in lands)

    best = (worst(0.0, 0.0), 0.0, 0.0)
    if best[0] <= target_m:
        return 0.0, 0.0
    # the smallest tilt that brings the worst landing within target_m, else the best one
    alphas = sorted(np.linspace(-da_max, da_max, n_grid), key=abs)
    for db in np.linspace(0.0, -db_max, n_grid):
        for da in alphas:
            w = worst(float(da), float(db))
            if w <= target_m:
                return float(da), float(db)
            if w < best[0]:
                best = (w, float(da), float(db))
    db_in = inner_bound_rad(em)
    if not inner or db_in <= db_max:
        return best[1], best[2]
    # below the rim bound, over the opening: the best pose (the depth costs only the dwell's
    # descent, and it is what keeps an overestimated light object in the box)
    for db in np.linspace(-db_max, -db_in, n_grid)[1:]:
        for da in alphas:
            if over_opening(em, float(da), float(db)):
                w = worst(float(da), float(db))
                if w < best[0]:
                    best = (w, float(da), float(db))
    return best[1], best[2]
