r"""The controller outputs :math:`(\Delta p_\alpha, \Delta p_\beta)` the bellows limit allows.

Through the Delta Representation (:mod:`softarm.allocation`) bellows i is

.. math:: p_i = \max_j \left\{ p^0_i + \frac{n_i}{n_j} (\bar p - p^0_j) \right\},
          \qquad p^0 = C^+ \Delta p,

with the balance pattern n > 0 of the placement (n = (1, 1, 1) and eqs. (3)-(5) for the
paper's). Every bellows stays at or below :math:`P = p_{max} - \text{margin}` exactly when each
affine piece does, i.e. on the convex polygon

.. math:: (e_i - \tfrac{n_i}{n_j} e_j)^\top C^+ \Delta p \le P - \tfrac{n_i}{n_j}\,\bar p,
          \qquad i \ne j

(six half-planes; the pieces i = j only ask :math:`\bar p \le P`). For the paper's placement the
rows are ± the pairwise differences :math:`p_X - p_Y` and the polygon is the hexagon
:math:`\|S\Delta p\|_\infty \le p_{max} - \bar p - \text{margin}` of the constrained learning
(:mod:`softarm.ilc.constrained_rows`): along α it reaches :math:`\tfrac{\sqrt3}{2}(P - \bar p)`,
along β :math:`P - \bar p`. An optional user cap :math:`|\Delta p_a| \le \Delta p_{cap}` adds the
four rows of a box.

:meth:`DpRegion.project` returns the Euclidean nearest point of the polygon (on a face it clips
the component along the face's normal and keeps the other, so for a box it is the per-axis clip
of a saturated PID). Polygons of ≤ 10 half-planes in the plane: the nearest point is the input
itself, the foot on one of the lines, or a vertex, so all of them are tried (≤ 55 candidates).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray

from softarm.allocation import BellowsGeometry

Array = NDArray[np.float64]
#: Feasibility tolerance of a candidate point [bar] (rounding of the 2 × 2 solves).
TOL_BAR = 1e-12


@cache
def bellows_rows(geometry: BellowsGeometry) -> tuple[Array, Array]:
    r"""Rows :math:`a_{ij} = (e_i - \tfrac{n_i}{n_j} e_j)^\top C^+` and weights
    :math:`w_{ij} = n_i/n_j` of the six pieces i ≠ j (module docstring), shapes (6, 2), (6,)."""
    n, ci = geometry.balance, geometry.pinv
    rows, weights = [], []
    for i in range(3):
        for j in range(3):
            if i != j:
                w = float(n[i] / n[j])
                rows.append(ci[i] - w * ci[j])
                weights.append(w)
    return np.array(rows, dtype=float), np.array(weights, dtype=float)


@dataclass(frozen=True)
class DpRegion:
    """Convex polygon ``normals @ Δp ≤ bounds`` of allowed controller outputs [bar]."""

    normals: Array
    bounds: Array

    def contains(self, u: Array) -> bool:
        """True when ``u`` satisfies every row (to :data:`TOL_BAR`)."""
        return bool(np.all(self.normals @ u <= self.bounds + TOL_BAR))

    @cached_property
    def vertices(self) -> Array:
        """Vertices of the polygon, shape (k, 2): the pairwise intersections of its lines that
        satisfy every row (Cramer's rule; k = 0 when it is empty)."""
        a, b = self.normals, self.bounds
        k, m = np.triu_indices(len(b), 1)
        det = a[k, 0] * a[m, 1] - a[k, 1] * a[m, 0]
        ok = np.abs(det) > 1e-12
        k, m, det = k[ok], m[ok], det[ok]
        x = (b[k] * a[m, 1] - b[m] * a[k, 1]) / det
        y = (a[k, 0] * b[m] - a[m, 0] * b[k]) / det
        p = np.column_stack([x, y])
        return p[np.all(p @ a.T <= b + TOL_BAR, axis=1)]

    @cached_property
    def extent(self) -> tuple[Array, Array]:
        """Bounding box (lower, upper) of the polygon per axis [bar]."""
        v = self.vertices
        if v.shape[0] == 0:
            raise ValueError("the Δp region is empty")
        return v.min(axis=0), v.max(axis=0)

    def project(self, u: Array) -> Array:
        """Nearest point of the polygon to ``u`` [bar] (``u`` itself when inside).

        Raises
        ------
        ValueError
            The polygon is empty.
        """
        u = np.asarray(u, dtype=float)
        if self.contains(u):
            return u
        a, b = self.normals, self.bounds
        feet = u - ((a @ u - b) / np.einsum("ij,ij->i", a, a))[:, None] * a
        feet = feet[np.all(feet @ a.T <= b + TOL_BAR, axis=1)]
        cand = np.vstack([feet, self.vertices])
        if cand.shape[0] == 0:
            raise ValueError("the Δp region is empty")
        return np.asarray(cand[np.argmin(np.sum((cand - u) ** 2, axis=1))], dtype=float)


@lru_cache(maxsize=512)  # a trajectory repeats its p̄ samples trial after trial
def dp_region(
    geometry: BellowsGeometry,
    pbar_bar: float,
    p_max_bar: float | None,
    margin_bar: float = 0.0,
    cap_bar: float | None = None,
) -> DpRegion:
    """The allowed Δp at stiffness ``pbar_bar`` [bar] (module docstring).

    Parameters
    ----------
    geometry : BellowsGeometry
        Bellows placement of ξ.
    pbar_bar : float
        p̄ of the command [bar] (the lowest bellows).
    p_max_bar : float or None
        Highest allowed bellows pressure [bar] (``safety.max_pressure_bar``); None: no
        pressure rows.
    margin_bar : float
        Back-off below ``p_max_bar`` [bar], ≥ 0.
    cap_bar : float or None
        User cap |Δp_a| ≤ cap [bar] per axis; None: none.

    Raises
    ------
    ValueError
        Neither a pressure limit nor a cap, or a p̄ that leaves no room below the limit
        (p̄ · max n / min n ≥ p_max − margin), naming the values.
    """
    rows: list[Array] = []
    bounds: list[Array] = []
    if p_max_bar is not None:
        a, w = bellows_rows(geometry)
        top = p_max_bar - margin_bar
        if pbar_bar * float(w.max()) >= top:
            raise ValueError(
                f"p̄ = {pbar_bar:g} bar leaves no Δp below safety.max_pressure_bar "
                f"({p_max_bar:g}) − control.pressure_margin_bar ({margin_bar:g}) bar"
            )
        rows.append(a)
        bounds.append(top - w * pbar_bar)
    if cap_bar is not None:
        rows.append(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]))
        bounds.append(np.full(4, float(cap_bar)))
    if not rows:
        raise ValueError("the Δp region needs a pressure limit or a cap (control.dp_limit_bar)")
    return DpRegion(np.vstack(rows), np.concatenate(bounds))
