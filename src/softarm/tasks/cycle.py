r"""The pick-and-place cycle (paper Sec. VI-B): phases, gripper commands, warm start, resampling.

Cycle
-----
On the 50 Hz grid (:math:`t_n = n\,T_s`) the cycle starts and ends at the pick pose with
:math:`\bar p = \bar p_{lo}` and no assumed load, so cycles repeat back to back:

====== =========== ===============================================================================
group  phase       what happens (defaults)
====== =========== ===============================================================================
I      pick_hold   hold the pick pose, vacuum off (0.10 s)
I      approach    :math:`\bar p_{lo} \to \bar p_{hi}` (R 347.9 → 353.9 mm), vacuum on; the cup
                   meets the face (351 mm) half way up and seals (0.40 s)
I      adhere      dwell at :math:`\bar p_{hi}`; planned load 0 → m (0.12 s)
I      retract     :math:`\bar p_{hi} \to \bar p_{lo}` with the object (0.40 s)
II     carry       α pick → place, β lifted by ``lift_deg`` (clears the tray) (0.60 s)
II     place_dwell settle over the box (0.14 s)
E      eject       ejection pulse, assumed load m → 0 (min-jerk) (0.06 s)
III    release     hold after the release (0.14 s)
III    return      α place → pick without load (0.30 s)
III    return_hold hold until the period ``cycle_s`` (0.52 s)
====== =========== ===============================================================================

Every transition is the min-jerk :math:`s(\tau) = 10\tau^3 - 15\tau^4 + 6\tau^5` of
:mod:`softarm.control.trajectories`, so α, β, p̄ and the assumed mass are continuous with zero
slope at every phase boundary. The planned load is what the controller assumes with
``mass_schedule = "planned"``; with ``"measured"`` (default) the load is scheduled from the
measured grip instead (:class:`softarm.tasks.pick_and_place.GripScheduledPolicy`) and the plan
only provides the release ramp. The default period is 139 samples = 2.78 s (paper); the carry
starts at 1.02 s and the ejection at 1.76 s (paper Fig. 11 marks 0.00, 1.02, 1.57, 1.89 s).
``time_scale`` multiplies every duration except the ejection pulse (rounded to samples); the
pick's p̄ ramps and seal dwell are scaled by at least ``pick_min_scale`` (default 1: not
compressed) as far as the period allows, the final hold giving up its slack
(:func:`pick_scale`).

Warm start
----------
Each phase's correction, learnt alone on its task trajectory, is copied into the cycle aligned on
its anchor phase (``approach``, ``carry``, ``return``): :math:`u_n = u^{task}_{n - a_c + a_t}`
(index clamped to the task). Windows meet at seams ``lead`` samples before each anchor (the
task's own hold before its move); at a seam s the two sources are cross-faded over B samples
with the raised cosine :math:`w_i = \tfrac12 (1 - \cos(\pi (i + \tfrac12)/B))`, i = 0 … B−1,
starting at :math:`s - \lfloor B/2 \rfloor`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Vacuum
from softarm.config import PickAndPlace, StackConfig
from softarm.control import trajectories as tr

Array = NDArray[np.float64]
FINE_PHASES = (
    "pick_hold",
    "approach",
    "adhere",
    "retract",
    "carry",
    "place_dwell",
    "eject",
    "release",
    "return",
    "return_hold",
)
GROUPS = {
    "I": ("pick_hold", "retract"),
    "II": ("carry", "place_dwell"),
    "E": ("eject", "eject"),
    "III": ("release", "return_hold"),
}
ANCHORS = {"pick": "approach", "carry": "carry", "return": "return"}


@dataclass(frozen=True)
class CycleTiming:
    """Durations of the cycle's phases after scaling [s] (multiples of dt)."""

    dt_s: float
    pick_hold_s: float
    pick_ramp_s: float
    pick_dwell_s: float
    carry_s: float
    place_dwell_s: float
    eject_s: float
    release_hold_s: float
    return_s: float
    return_hold_s: float

    @property
    def cycle_s(self) -> float:
        """Period [s]: the sum of all phases."""
        return (
            self.pick_hold_s
            + 2 * self.pick_ramp_s
            + self.pick_dwell_s
            + self.carry_s
            + self.place_dwell_s
            + self.eject_s
            + self.release_hold_s
            + self.return_s
            + self.return_hold_s
        )


def object_mass_kg(cfg: StackConfig) -> float:
    """Object mass the plan assumes [kg]: ``pick_and_place.object_mass_kg``, the centre of
    ``object_mass_prior_kg`` (an unknown object, estimated online), or ``arm.load_mass_kg``."""
    pp = cfg.pick_and_place
    if pp.object_mass_prior_kg is not None:
        lo, hi = pp.object_mass_prior_kg
        return 0.5 * (lo + hi)
    return cfg.arm.load_mass_kg if pp.object_mass_kg is None else pp.object_mass_kg


def mass_unknown(cfg: StackConfig) -> bool:
    """Whether the object's mass is unknown to the stack (a prior range, estimated online)."""
    return cfg.pick_and_place.object_mass_prior_kg is not None


def _samples(value_s: float, dt_s: float, minimum: int) -> int:
    return max(minimum, round(value_s / dt_s))


def _counts(pp: PickAndPlace, dt_s: float, pick_scale: float) -> dict[str, int]:
    """Samples of every phase but the final hold: × ``time_scale`` (the ramps and the dwell
    × ``pick_scale``, the ejection pulse unscaled)."""
    s = pp.time_scale
    return {
        "pick_hold_s": _samples(pp.pick_hold_s * s, dt_s, 0),
        "pick_ramp_s": _samples(pp.pick_ramp_s * pick_scale, dt_s, 1),
        "pick_dwell_s": _samples(pp.pick_dwell_s * pick_scale, dt_s, 0),
        "carry_s": _samples(pp.carry_s * s, dt_s, 1),
        "place_dwell_s": _samples(pp.place_dwell_s * s, dt_s, 0),
        "eject_s": _samples(pp.eject_s, dt_s, 1),
        "release_hold_s": _samples(pp.release_hold_s * s, dt_s, 0),
        "return_s": _samples(pp.return_s * s, dt_s, 1),
    }


def _used(n: Mapping[str, int]) -> int:
    return sum(n.values()) + n["pick_ramp_s"]  # the ramp runs twice (up and down)


def pick_scale(pp: PickAndPlace, dt_s: float) -> float:
    r"""Scale of the pick's ramps and seal dwell: the largest
    :math:`s_p \in [s, \max(s, s_{min})]` (s = ``time_scale``, :math:`s_{min}` =
    ``pick_min_scale``, on a grid of 0.001) whose phases still fit the period
    ``cycle_s × s``; s itself when none does (the fit is then checked by :func:`cycle_timing`).

    A shorter cycle compresses every phase by s; the final hold (which does nothing) then pays
    for keeping the pick slower: the p̄ ramp's speed at the contact (the cup meets the face half
    way up the min-jerk ramp, at its peak rate :math:`\tfrac{15}{8}\,\Delta R / T_{ramp}`)
    and the seal dwell are what the pick's accuracy at the contact and the seal depend on.
    """
    s = pp.time_scale
    top = max(s, pp.pick_min_scale)
    total = round(pp.cycle_s * s / dt_s)
    for k in range(round((top - s) * 1000), 0, -1):
        sp = s + k / 1000
        if _used(_counts(pp, dt_s, sp)) <= total:
            return sp
    return s


def cycle_timing(pp: PickAndPlace, dt_s: float) -> CycleTiming:
    """Phase durations: config × ``time_scale`` (not the ejection; the pick's ramps and dwell ×
    :func:`pick_scale`), rounded to whole samples of ``dt_s`` (the outer period,
    ``timing.outer_dt_s``).

    The final hold fills the period ``cycle_s × time_scale``; it must not be negative.

    Raises
    ------
    TrajectoryError
        If the phases do not fit in the period.
    """
    n = _counts(pp, dt_s, pick_scale(pp, dt_s))
    used = _used(n)
    total = round(pp.cycle_s * pp.time_scale / dt_s)
    if total < used:
        raise tr.TrajectoryError(
            f"pick_and_place: the phases need {used * dt_s:.2f} s but cycle_s × time_scale = "
            f"{total * dt_s:.2f} s; lengthen cycle_s or shorten the phases"
        )
    return CycleTiming(
        dt_s, **{k: v * dt_s for k, v in n.items()}, return_hold_s=(total - used) * dt_s
    )


@dataclass(frozen=True)
class Cycle:
    """One cycle: the reference (with phases), the gripper command per sample, its timing."""

    trajectory: tr.Trajectory
    vacuum: tuple[Vacuum, ...]
    timing: CycleTiming
    mass_kg: float

    def window(self, group: str) -> slice:
        """Samples of group ``I``, ``II``, ``E`` or ``III`` (or of a fine phase)."""
        return self.trajectory.phase(group)

    def with_preroll(self, preroll_s: float) -> Cycle:
        """The cycle preceded by ``preroll_s`` of feedback hold at its start pose (vacuum off);
        the phase ``preroll`` is masked by the learning."""
        n = round(preroll_s / self.trajectory.dt_s)
        if n <= 0:
            return self
        t = self.trajectory
        head = tr.hold(
            n * t.dt_s,
            math.degrees(t.alpha_rad[0]),
            math.degrees(t.beta_rad[0]),
            float(t.pbar_bar[0]),
            float(t.mass_kg[0]),
            name="preroll",
            dt_s=t.dt_s,
        )
        full = tr.concatenate([head, t])
        return Cycle(full, (Vacuum.OFF,) * n + self.vacuum, self.timing, self.mass_kg)


class _Segments:
    """Appends min-jerk segments of (α, β, p̄, m) and their gripper command."""

    def __init__(self, start: Sequence[float], dt_s: float) -> None:
        self.dt = dt_s
        self.cols: list[list[float]] = [[float(v)] for v in start]
        self.vac: list[Vacuum] = [Vacuum.OFF]
        self.phases: list[tr.Phase] = []

    def add(
        self,
        name: str,
        duration_s: float,
        vacuum: Vacuum,
        targets: Sequence[float | None] = (None, None, None, None),
        lift_rad: float = 0.0,
        lift_peak: float = 0.5,
    ) -> None:
        n = round(duration_s / self.dt)
        if n == 0:
            self.phases.append(tr.Phase(name, len(self.vac), len(self.vac)))
            return
        s = tr.min_jerk(n)[1:]
        for i, target in enumerate(targets):
            a = self.cols[i][-1]
            b = a if target is None else float(target)
            seg = np.full(n, a) if a == b else a * (1.0 - s) + b * s
            if i == 1 and lift_rad:
                seg = seg + lift_rad * tr.lift_bump(n, lift_peak)[1:]
            self.cols[i] += seg.tolist()
        start = len(self.vac)
        self.vac += [vacuum] * n
        self.phases.append(tr.Phase(name, start, start + n))


def approach_range(pp: PickAndPlace, pbar_range_bar: tuple[float, float]) -> tuple[float, float]:
    """(p̄_lo, p̄ at the top of the approach) [bar]: ``pick_and_place.approach_pbar_bar`` or
    the range's top.

    Raises
    ------
    TrajectoryError
        If the approach's p̄ is not above p̄_lo and inside the range, naming the field.
    """
    lo, hi = pbar_range_bar
    top = hi if pp.approach_pbar_bar is None else float(pp.approach_pbar_bar)
    if not lo < top <= hi:
        raise tr.TrajectoryError(
            f"pick_and_place.approach_pbar_bar = {top:g} bar must lie in ({lo:g}, {hi:g}] bar, "
            "the p̄ range"
        )
    return lo, top


def build_cycle(
    pp: PickAndPlace,
    mass_kg: float,
    pbar_range_bar: tuple[float, float],
    *,
    dt_s: float,
) -> Cycle:
    """The cycle of the module docstring for the configured locations, mass and timing.

    Parameters
    ----------
    pp : PickAndPlace
        Locations [deg], timing [s] and scale.
    mass_kg : float
        Object mass assumed by the controller's schedule [kg].
    pbar_range_bar : (float, float)
        (p̄_lo, p̄_hi) [bar]: carry/return at p̄_lo, the axial approach to p̄_hi (or to
        ``pp.approach_pbar_bar``, :func:`approach_range`).
    dt_s : float
        Sample time [s]: the outer period (``timing.outer_dt_s``).
    """
    tm = cycle_timing(pp, dt_s)
    lo, hi = approach_range(pp, pbar_range_bar)
    pa, pb = math.radians(pp.pick_alpha_deg), math.radians(pp.pick_beta_deg)
    qa, qb = math.radians(pp.place_alpha_deg), math.radians(pp.place_beta_deg)
    g = _Segments((pa, pb, lo, 0.0), dt_s)
    on = Vacuum.ON
    g.add("pick_hold", tm.pick_hold_s, Vacuum.OFF)
    g.add("approach", tm.pick_ramp_s, on, (None, None, hi, None))
    if tm.pick_dwell_s > 0:
        g.add("adhere", tm.pick_dwell_s, on, (None, None, None, mass_kg))
    else:
        g.add("adhere", 0.0, on)
        g.cols[3][-1] = mass_kg  # no dwell: the planned load steps in at the top of the ramp
    g.add("retract", tm.pick_ramp_s, on, (None, None, lo, None))
    g.add("carry", tm.carry_s, on, (qa, qb, None, None), math.radians(pp.lift_deg), pp.lift_peak)
    g.add("place_dwell", tm.place_dwell_s, on)
    g.add("eject", tm.eject_s, Vacuum.EJECT, (None, None, None, 0.0))
    g.add("release", tm.release_hold_s, Vacuum.OFF)
    g.add("return", tm.return_s, Vacuum.OFF, (pa, pb, None, None))
    g.add("return_hold", tm.return_hold_s, Vacuum.OFF)
    fine = {p.name: p for p in g.phases}
    groups = [tr.Phase(k, fine[a].start, fine[b].stop) for k, (a, b) in GROUPS.items()]
    a, b, p, m = (np.asarray(c) for c in g.cols)
    traj = tr.Trajectory(dt_s, a, b, p, np.clip(m, 0.0, None), (*g.phases, *groups))
    return Cycle(traj, tuple(g.vac), tm, mass_kg)


def check_cycle(cycle: Cycle, model: object | None, limits: tr.TrajectoryLimits) -> None:
    """Trajectory checks (angles, p̄, mass, static pressure with a model) and periodicity."""
    t = cycle.trajectory
    tr.check_trajectory(t, model, limits)  # type: ignore[arg-type]
    for name in ("alpha_rad", "beta_rad", "pbar_bar", "mass_kg"):
        v = getattr(t, name)
        if abs(float(v[-1] - v[0])) > 1e-9:
            raise tr.TrajectoryError(f"cycle does not close: {name} ends at {v[-1]:.6g}")


# --- warm start ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class PhaseSource:
    """A phase learnt alone: its task trajectory and learnt correction [rad] per axis."""

    trajectory: tr.Trajectory
    correction: Mapping[str, Array]
    anchor: str
    lead: int


def _mapped(src: PhaseSource, axis: str, anchor_cycle: int, n: int) -> Array:
    u = np.asarray(src.correction[axis], dtype=float)
    k = np.arange(n) - anchor_cycle + src.trajectory.phase(src.anchor).start
    return np.asarray(u[np.clip(k, 0, u.size - 1)], dtype=float)


def raised_cosine(width: int) -> Array:
    """Cross-fade weights :math:`w_i = (1 - \\cos(\\pi (i + 1/2)/B))/2`, i = 0 … B−1."""
    i = np.arange(width)
    return np.asarray(0.5 * (1.0 - np.cos(np.pi * (i + 0.5) / width)), dtype=float)


def blend(pieces: Sequence[Array], seams: Sequence[int], width: int) -> Array:
    """Piece j on [seam_{j−1}, seam_j); raised-cosine cross-fades of ``width`` samples.

    ``pieces`` are full-length candidate signals; ``seams`` the sample indices where piece j
    hands over to piece j + 1 (len(seams) = len(pieces) − 1).
    """
    out = np.array(pieces[0], dtype=float)
    n = out.size
    for j, s in enumerate(seams):
        nxt = np.asarray(pieces[j + 1], dtype=float)
        out[s:] = nxt[s:]
        if width > 0:
            k0 = s - width // 2
            w = raised_cosine(width)
            ks = np.arange(k0, k0 + width)
            ok = (ks >= 0) & (ks < n)
            prev = np.asarray(pieces[j], dtype=float)
            out[ks[ok]] = (1.0 - w[ok]) * prev[ks[ok]] + w[ok] * nxt[ks[ok]]
    return out


def warm_start(
    cycle: Cycle, sources: Mapping[str, PhaseSource], width: int, axes: Sequence[str]
) -> dict[str, Array]:
    """Warm-start correction of the (pre-rolled) cycle from the phases learnt alone.

    ``sources`` has keys ``pick``, ``carry``, ``return`` (see the module docstring).
    """
    t = cycle.trajectory
    n = t.n_samples
    order = ("pick", "carry", "return")
    anchors = {k: t.phase(ANCHORS[k]).start for k in order}
    seams = [anchors[k] - sources[k].lead for k in order[1:]]
    out: dict[str, Array] = {}
    for a in axes:
        pieces = [_mapped(sources[k], a, anchors[k], n) for k in order]
        out[a] = blend(pieces, seams, width)
    return out


def lead_samples(task: tr.Trajectory, anchor: str, preroll: int) -> int:
    """Samples of the task's own hold before its anchor move (after the pre-roll)."""
    return max(0, task.phase(anchor).start - max(preroll, 0))


# --- resampling onto a changed cycle ------------------------------------------------------------
def knots(traj: tr.Trajectory) -> Array:
    """Sample indices of the phase boundaries: 0, then the last sample of every fine phase
    (and of the pre-roll, if any), in time order."""
    names = (("preroll",) if any(p.name == "preroll" for p in traj.phases) else ()) + FINE_PHASES
    ks = [0.0] + [float(traj.phase(nm).stop - 1) for nm in names]
    return np.maximum.accumulate(np.asarray(ks))


def resample(u: Array, old: tr.Trajectory, new: tr.Trajectory) -> Array:
    """Correction ``u`` of cycle ``old`` mapped onto cycle ``new`` phase by phase.

    New sample k maps to the old fractional index given by the piecewise-linear map between the
    two cycles' phase boundaries (:func:`knots`); u is interpolated linearly there.
    """
    k_new, k_old = knots(new), knots(old)
    if k_new.size != k_old.size:
        raise ValueError("cycles have different phase structures")
    keep = np.concatenate([[True], np.diff(k_new) > 0])  # empty phases add no knot
    k_new, k_old = k_new[keep], k_old[keep]
    pos = np.interp(np.arange(new.n_samples), k_new, k_old)
    return np.asarray(np.interp(pos, np.arange(old.n_samples), np.asarray(u, float)), float)
