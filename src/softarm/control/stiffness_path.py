r"""Planned stiffness along the trajectory: :math:`\bar p(t)` as part of the motion.

The pick-and-place cycle (:mod:`softarm.tasks.cycle`) raises p̄ only for the axial approach; in the
carry, the ejection and the return it holds :math:`\bar p_{lo}`. A *stiffness path* adds a smooth
offset to the planned p̄ of those phases,

.. math::

    \bar p(t_n) = \bar p_{base}(t_n) + \sum_{j} c_j\,\varphi_j(n), \qquad c_j \ge 0 \ \text{[bar]},

over three basis functions :math:`\varphi_j` (``carry``, ``eject``, ``return``). They are the
*min-jerk hat functions* of the knots below: between two consecutive knots
:math:`(n_a, v_a), (n_b, v_b)` the offset is :math:`v_a + (v_b - v_a)\,s((n - n_a)/(n_b - n_a))`
with :math:`s(\tau) = 10\tau^3 - 15\tau^4 + 6\tau^5` (the cycle's own transitions), so p̄ keeps
zero slope and curvature at every knot, and the offset lies between the two knot values — the
hats form a partition of unity, and :math:`0 \le \sum_j c_j \varphi_j \le \max_j c_j`.

==================== ================= ===========================================================
knot                 value             meaning
==================== ================= ===========================================================
carry start          0                 p̄ leaves p̄_lo where the pick's retraction ended
carry middle         ``carry_bar``     stiffer through the loaded swing
place_dwell middle   ``eject_bar``     stiffer when arriving over the box
release end          ``eject_bar``     … held through the ejection and the release
return middle        ``return_bar``    stiffer through the unloaded return
return end           0                 back to p̄_lo: the cycle closes
==================== ================= ===========================================================

With ``return_shape="rise_hold"`` the return's offset instead stays at ``return_bar`` to the end of
phase ``return`` and falls back to 0 over ``return_hold`` (knots ``return stop`` = ``return_bar``,
``return_hold stop`` = 0). Why: in the Delta Representation the lowest bellows sits at p̄, so the
60° return reverses Δp by *venting* the high bellows to p̄ while the other one waits at p̄. A p̄
that rises during the swing takes part of that reversal from filling instead (the lowest
bellows and the third one rise with p̄), and the valves fill about 2.8 times faster than they
vent on the twin (``softarm.model.valve_rates``); the hat's fall inside the return would vent all
three bellows again during the swing. The fall over the hold is slow enough for the venting
rate (checked by the constrained update's :class:`~softarm.ilc.constrained_rows.
ActuationLimits`). Without a ``return_hold`` phase the shape is the hat.

Knots whose phase the trajectory does not hold are skipped; before the first knot the offset is
0 and after the last one the last value is held (a task that is only the carry ends stiff). The
result is bounded by the identified model's range (:func:`apply_path` refuses a path whose
p̄ leaves it, naming the coefficient); the bellows limit through the Delta Representation is
checked by :func:`softarm.control.trajectories.check_trajectory` on the returned trajectory.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softarm.control.trajectories import Trajectory, TrajectoryError, min_jerk

Array = NDArray[np.float64]
COEFFS = ("carry_bar", "eject_bar", "return_bar")
RETURN_SHAPES = ("hat", "rise_hold")
# (phase, where in the phase, coefficient or None for 0)
KNOTS: tuple[tuple[str, str, str | None], ...] = (
    ("carry", "start", None),
    ("carry", "mid", "carry_bar"),
    ("place_dwell", "mid", "eject_bar"),
    ("release", "stop", "eject_bar"),
    ("return", "mid", "return_bar"),
    ("return", "stop", None),
)
#: the return's knots of ``return_shape="rise_hold"`` (module doc)
RISE_HOLD_KNOTS: tuple[tuple[str, str, str | None], ...] = (
    *KNOTS[:-1],
    ("return", "stop", "return_bar"),
    ("return_hold", "stop", None),
)


def _check_shape(return_shape: str) -> None:
    if return_shape not in RETURN_SHAPES:
        raise ValueError(f"return_shape must be one of {RETURN_SHAPES}, got {return_shape!r}")


@dataclass(frozen=True)
class StiffnessPath:
    """Coefficients :math:`c_j` [bar] of the three basis functions (all 0: the constant p̄)."""

    carry_bar: float = 0.0
    eject_bar: float = 0.0
    return_bar: float = 0.0

    def __post_init__(self) -> None:
        for name in COEFFS:
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 5.0):
                raise ValueError(f"stiffness_path.{name} must be in [0, 5] bar, got {v!r}")

    @property
    def vector(self) -> Array:
        """(carry, eject, return) [bar]."""
        return np.array([getattr(self, n) for n in COEFFS], dtype=float)

    @classmethod
    def from_vector(cls, c: Sequence[float]) -> StiffnessPath:
        """From (carry, eject, return) [bar]."""
        if len(c) != len(COEFFS):
            raise ValueError(f"a stiffness path has {len(COEFFS)} coefficients, got {len(c)}")
        return cls(*(float(v) for v in c))

    @property
    def is_zero(self) -> bool:
        """Whether every coefficient is 0 (the path leaves p̄ as planned)."""
        return not np.any(self.vector)


def _knot_index(traj: Trajectory, phase: str, where: str) -> int | None:
    try:
        sl = traj.phase(phase)
    except KeyError:
        return None
    if where == "start":
        return max(sl.start - 1, 0)  # a phase begins at the pose of the sample before it
    if where == "stop":
        return max(sl.stop - 1, 0)
    return (sl.start - 1 + sl.stop - 1) // 2


def _knots(traj: Trajectory, return_shape: str) -> list[tuple[int, str | None]]:
    _check_shape(return_shape)
    table = KNOTS
    if return_shape == "rise_hold" and _knot_index(traj, "return_hold", "stop") is not None:
        table = RISE_HOLD_KNOTS
    return [(k, c) for ph, w, c in table if (k := _knot_index(traj, ph, w)) is not None]


def basis(traj: Trajectory, return_shape: str = "hat") -> Array:
    r"""Basis functions :math:`\varphi_j(n)`, shape (3, N), rows in the order of ``COEFFS``
    (``return_shape``: the return's, module doc)."""
    knots = _knots(traj, return_shape)
    n = traj.n_samples
    return np.vstack([_piecewise(n, [(k, float(c == name)) for k, c in knots]) for name in COEFFS])


def _piecewise(n: int, vals: list[tuple[int, float]]) -> Array:
    """Min-jerk segments between the knots ``(sample, value)``, shape (n,): 0 before the first
    knot, the last value after the last one."""
    row = np.zeros(n)
    for (ka, va), (kb, vb) in itertools.pairwise(vals):
        if kb > ka:
            row[ka : kb + 1] = va + (vb - va) * min_jerk(kb - ka)
    if vals:
        row[vals[-1][0] :] = vals[-1][1]
    return row


def offset(traj: Trajectory, path: StiffnessPath, return_shape: str = "hat") -> Array:
    """The p̄ offset :math:`\\sum_j c_j \\varphi_j(n)` [bar] along ``traj``."""
    return np.asarray(path.vector @ basis(traj, return_shape), dtype=float)


def apply_path(
    traj: Trajectory,
    path: StiffnessPath,
    pbar_range_bar: tuple[float, float],
    return_shape: str = "hat",
) -> Trajectory:
    """``traj`` with the path's offset added to its planned p̄ [bar].

    Raises
    ------
    TrajectoryError
        If p̄ would leave ``pbar_range_bar`` (the identified model's range), naming the
        coefficient responsible and its allowed range.
    """
    if path.is_zero:
        return traj
    lo, hi = pbar_range_bar
    phi = basis(traj, return_shape)
    p = np.asarray(traj.pbar_bar, dtype=float) + path.vector @ phi
    if np.max(p) > hi + 1e-12:
        worst = int(np.argmax(p))
        name = COEFFS[int(np.argmax(phi[:, worst] * path.vector))]
        head = hi - float(traj.pbar_bar[worst])
        raise TrajectoryError(
            f"stiffness_path.{name} = {getattr(path, name):g} bar raises p̄ to {p[worst]:.3f} bar "
            f"at t = {worst * traj.dt_s:.2f} s, beyond the identified range [{lo:g}, {hi:g}] bar; "
            f"allowed [0, {head:.3f}] bar"
        )
    return dataclasses.replace(traj, pbar_bar=p)


def max_coefficients(traj: Trajectory, pbar_range_bar: tuple[float, float]) -> Array:
    """Largest value of each coefficient that keeps p̄ within ``pbar_range_bar`` [bar]."""
    phi = basis(traj)
    head = pbar_range_bar[1] - np.asarray(traj.pbar_bar, dtype=float)
    out = np.empty(len(COEFFS))
    for j in range(len(COEFFS)):
        on = phi[j] > 1e-12
        out[j] = float(np.min(head[on] / phi[j][on])) if np.any(on) else 0.0
    return np.maximum(out, 0.0)


def return_alone(
    traj: Trajectory,
    return_bar: float,
    pbar_range_bar: tuple[float, float],
    return_shape: str = "hat",
    fall_samples: int = 0,
) -> Trajectory:
    """The return learnt alone (``softarm learn --task return``) with the path's return
    coefficient: the offset rises by min-jerk from 0 at the start of phase ``return`` to
    ``return_bar`` [bar] at its middle and falls back to 0 at its end (in the cycle the same
    knot is reached from the ejection's; alone, the return starts from p̄ as planned).

    With ``return_shape="rise_hold"`` it stays at ``return_bar`` to the end of the return and
    falls over the ``fall_samples`` after it (the cycle's return hold, so that the return alone
    has the cycle's p̄; module doc); with ``fall_samples`` < 1 the shape is the hat.
    """
    _check_shape(return_shape)
    if return_bar == 0.0:
        return traj
    path = StiffnessPath(return_bar=return_bar)
    ka, kb, kc = (_knot_index(traj, "return", w) for w in ("start", "mid", "stop"))
    if ka is None or kb is None or kc is None or not ka < kb < kc:
        raise TrajectoryError("the trajectory has no return phase of at least 3 samples")
    fall = min(int(fall_samples), traj.n_samples - 1 - kc)
    knots = [(ka, 0.0), (kb, 1.0), (kc, 0.0)]  # the hat
    if return_shape == "rise_hold" and fall >= 1:
        knots = [(ka, 0.0), (kb, 1.0), (kc, 1.0), (kc + fall, 0.0)]
    off = return_bar * _piecewise(traj.n_samples, knots)
    pbar = np.asarray(traj.pbar_bar, dtype=float) + off
    lo, hi = pbar_range_bar
    if np.any(pbar > hi + 1e-12) or np.any(pbar < lo - 1e-12):
        raise TrajectoryError(
            f"stiffness_path.return_bar = {path.return_bar:g} takes p̄ outside the identified "
            f"range [{lo:g}, {hi:g}] bar"
        )
    return dataclasses.replace(traj, pbar_bar=pbar)
