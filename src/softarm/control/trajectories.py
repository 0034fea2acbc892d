"""Reference trajectories for the 50 Hz angle loop: (α, β) [rad], p̄ [bar] and the assumed load [kg].

A :class:`Trajectory` holds samples at ``t_n = n·dt`` (n = 0 … N−1, dt = the outer period), the last
sample being the end point, plus named phases (half-open sample ranges). Every transition is a
minimum-jerk quintic :math:`s(\\tau) = 10\\tau^3 - 15\\tau^4 + 6\\tau^5`, τ ∈ [0, 1], with zero
velocity and acceleration at both ends, so trajectories are C² (stop at every waypoint) and
waypoints are hit exactly at their sample. Durations must be integer multiples of dt.

Built-ins follow the paper's pick-and-place (Sec. VI): :func:`pick` (p̄ ramp over the arm's range
at held angles, on the paper's arm 1.0 → 1.2 bar, which extends it radially from R0 = 347.9 to
353.9 mm, the load attached at the top),
:func:`carry` (≈ 60° in α in 0.6 s with the load, β lifted on the way), :func:`return_move`
(≈ 60° back in 0.3 s without load), :func:`hold` and :func:`pbar_ramp`; :func:`concatenate` joins
them. User trajectories come from waypoints (:mod:`softarm.control.waypoints`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softarm.allocation import BellowsGeometry, xi
from softarm.control.feedback import LPVModelLike
from softarm.control.feedforward import static_hold_dp

# The paper's 50 Hz outer period; no builder here defaults to it: every trajectory takes its
# dt_s from timing.outer_rate_hz (StackConfig.timing.outer_dt_s), and a trial refuses a
# trajectory whose dt_s is not its backend's outer period (tasks.tracking.check_sample_time).
DT_S = 0.02
Array = NDArray[np.float64]
PressureMap = Callable[[Array, Array, Array], tuple[Array, Array, Array]]


class TrajectoryError(ValueError):
    """Invalid trajectory or waypoint; the message names the waypoint/sample, field and range."""


@dataclass(frozen=True)
class Phase:
    """Named phase: the samples ``start <= n < stop`` it produced.

    A transition phase begins at the pose of sample ``start − 1`` (time (start − 1)·dt) and ends
    exactly at sample ``stop − 1``; sample 0 is the initial pose and belongs to no phase.
    """

    name: str
    start: int
    stop: int


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Sampled reference; arrays of equal length N ≥ 1, read-only."""

    dt_s: float
    alpha_rad: Array
    beta_rad: Array
    pbar_bar: Array
    mass_kg: Array
    phases: tuple[Phase, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise TrajectoryError(f"dt_s must be in (0, inf), got {self.dt_s!r}")
        n = None
        for name in ("alpha_rad", "beta_rad", "pbar_bar", "mass_kg"):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
                raise TrajectoryError(f"{name} must be a non-empty finite 1-D array")
            if n is not None and arr.size != n:
                raise TrajectoryError(f"{name} has {arr.size} samples, expected {n}")
            n = arr.size
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        for p in self.phases:
            if not 0 <= p.start <= p.stop <= self.n_samples:
                raise TrajectoryError(f"phase {p.name!r} [{p.start}, {p.stop}) outside samples")

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.alpha_rad.size)

    @property
    def time_s(self) -> Array:
        """Sample times n·dt [s] (computed from the integer index, never accumulated)."""
        return np.asarray(np.arange(self.n_samples) * self.dt_s, dtype=np.float64)

    @property
    def duration_s(self) -> float:
        """(N − 1)·dt [s]: time of the last sample."""
        return (self.n_samples - 1) * self.dt_s

    def phase(self, name: str) -> slice:
        """Sample slice of the first phase called ``name``."""
        for p in self.phases:
            if p.name == name:
                return slice(p.start, p.stop)
        raise KeyError(name)


def min_jerk_at(tau: float) -> float:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ at one τ, clipped to [0, 1] first (s = 0 before, 1 after)."""
    t = min(max(tau, 0.0), 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t**2)


def min_jerk(n_steps: int) -> Array:
    """s(τ_k) = 10τ³ − 15τ⁴ + 6τ⁵ at τ_k = k/n, k = 0 … n (s(0) = 0, s(1) = 1 exactly)."""
    tau = np.arange(n_steps + 1) / n_steps
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def lift_bump(n_steps: int, peak: float) -> Array:
    """Bump b(τ) = τ^a (1−τ)^c / max, b(0) = b(1) = 0, max b = 1 at τ = ``peak``.

    Exponents a, c ≥ 3 (the smaller one is 3, the other sets the peak at a/(a+c)), so velocity and
    acceleration vanish at both ends.
    """
    if not 0.2 <= peak <= 0.8:
        raise TrajectoryError(f"lift_peak must be in [0.2, 0.8], got {peak!r}")
    a, c = (3.0, 3.0 * (1.0 - peak) / peak) if peak <= 0.5 else (3.0 * peak / (1.0 - peak), 3.0)
    tau = np.arange(n_steps + 1) / n_steps
    return tau**a * (1.0 - tau) ** c / (peak**a * (1.0 - peak) ** c)


def _steps(duration_s: float, dt_s: float, what: str) -> int:
    """Duration as an integer number of samples; it must be a non-negative multiple of dt."""
    if not (math.isfinite(duration_s) and 0.0 <= duration_s <= 1e6):
        raise TrajectoryError(f"{what} must be in [0, 1e6] s, got {duration_s!r}")
    n = round(duration_s / dt_s)
    if abs(n * dt_s - duration_s) > 1e-9:
        raise TrajectoryError(f"{what} must be a multiple of dt = {dt_s:g} s, got {duration_s!r}")
    return n


def _blend(start: float, end: float, s: Array) -> Array:
    """start (1 − s) + end s; exactly constant when start == end (held values stay bit-equal)."""
    return np.full(s.size, start) if start == end else start * (1.0 - s) + end * s


class _Builder:
    """Appends segments to a trajectory that starts at one pose (sample 0)."""

    def __init__(self, alpha: float, beta: float, pbar: float, mass: float, dt_s: float) -> None:
        self.dt = dt_s
        self.cols: list[list[Array]] = [[np.array([v])] for v in (alpha, beta, pbar, mass)]
        self.phases: list[Phase] = []
        self.n = 1

    def _last(self, i: int) -> float:
        return float(self.cols[i][-1][-1])

    def move(
        self,
        duration_s: float,
        name: str,
        targets: Sequence[float | None],
        lift: float = 0.0,
        lift_peak: float = 0.5,
    ) -> _Builder:
        """Min-jerk from the current values to ``targets`` (α, β, p̄, m; None: keep); β + lift·b."""
        n = _steps(duration_s, self.dt, f"{name}: duration_s")
        if n == 0:
            raise TrajectoryError(f"{name}: duration_s must be > 0")
        s = min_jerk(n)[1:]
        for i, target in enumerate(targets):
            start = self._last(i)
            end = start if target is None else target
            seg = _blend(start, end, s)
            if i == 1 and lift != 0.0:
                seg = seg + lift * lift_bump(n, lift_peak)[1:]
            self.cols[i].append(seg)
        self.phases.append(Phase(name, self.n, self.n + n))
        self.n += n
        return self

    def hold(self, duration_s: float, name: str, mass_to: float | None = None) -> _Builder:
        """Hold the angles and p̄; the mass may move (min-jerk) to ``mass_to``."""
        n = _steps(duration_s, self.dt, f"{name}: duration_s")
        if n == 0:
            return self
        s = min_jerk(n)[1:]
        for i in range(4):
            v = self._last(i)
            end = mass_to if (i == 3 and mass_to is not None) else v
            self.cols[i].append(_blend(v, end, s))
        self.phases.append(Phase(name, self.n, self.n + n))
        self.n += n
        return self

    def build(self) -> Trajectory:
        a, b, p, m = (np.concatenate(c) for c in self.cols)
        return Trajectory(self.dt, a, b, p, m, tuple(self.phases))


@dataclass(frozen=True)
class TrajectoryLimits:
    """Limits checked on waypoints and samples.

    Angles: |α|, |β| ≤ ``angle_limit_deg − angle_margin_deg`` (joint range ±75°, paper). Pressure:
    the largest bellows pressure for the static Δp that holds each sample's pose (stiffness
    k(p̄)θ/η plus the gravity feedforward along ``gravity_dir``), mapped to the three bellows by
    the arm's ξ (``bellows``), must be ≤ ``p_max_bar``. ``pbar_range_bar`` None: the model's
    identified range (without a model only 0 ≤ p̄ ≤ ``p_max_bar``: the builders check their
    output before any model is known, and the range is the arm's).

    ``bellows`` and ``gravity_dir`` describe the arm (``arm.bellows_angles_deg``,
    ``arm.orientation``; :func:`softarm.tasks.track_experiment.limits` fills them from the
    configuration). There is no default: the pressure check with a model needs both, so that it
    is right for any bellows placement and orientation.
    """

    angle_limit_deg: float = 75.0
    angle_margin_deg: float = 10.0
    p_max_bar: float = 3.0
    mass_max_kg: float = 1.0
    max_duration_s: float = 600.0
    pbar_range_bar: tuple[float, float] | None = None
    bellows: BellowsGeometry | None = None
    gravity_dir: tuple[float, float, float] | None = None

    @property
    def angle_max_deg(self) -> float:
        """Largest allowed |angle| [°]."""
        return self.angle_limit_deg - self.angle_margin_deg


def _arm_maps(
    limits: TrajectoryLimits, pressure_map: PressureMap | None
) -> tuple[PressureMap, tuple[float, float, float]]:
    """The arm's ξ (``pressure_map`` if given, else ``limits.bellows``) and gravity direction."""
    if limits.gravity_dir is None or (pressure_map is None and limits.bellows is None):
        raise ValueError(
            "the pressure check needs the arm: TrajectoryLimits.bellows (or pressure_map) and "
            "TrajectoryLimits.gravity_dir (from arm.bellows_angles_deg and arm.orientation)"
        )
    if pressure_map is not None:
        return pressure_map, limits.gravity_dir
    geometry = limits.bellows

    def arm_xi(pbar: Array, dpa: Array, dpb: Array) -> tuple[Array, Array, Array]:
        return xi(pbar, dpa, dpb, geometry)

    return arm_xi, limits.gravity_dir


def _pbar_range(model: LPVModelLike | None, limits: TrajectoryLimits) -> tuple[float, float]:
    if limits.pbar_range_bar is not None:
        return limits.pbar_range_bar
    return model.pbar_range_bar if model is not None else (0.0, limits.p_max_bar)


def check_trajectory(
    traj: Trajectory,
    model: LPVModelLike | None = None,
    limits: TrajectoryLimits | None = None,
    pressure_map: PressureMap | None = None,
    where: Callable[[int], str] | None = None,
) -> None:
    """Check every sample against the angle, p̄, mass and (with a model) pressure limits.

    With a model, the pressure check maps the static Δp of each pose to the bellows with
    ``pressure_map(pbar, dp_alpha, dp_beta) -> (p_A, p_B, p_C)`` [bar] or, when it is None, the
    arm's ξ for ``limits.bellows``; the gravity part of Δp acts along ``limits.gravity_dir``
    (both required then: :class:`TrajectoryLimits`). ``where(n)`` names sample ``n`` in
    messages (default: its time).

    Raises
    ------
    TrajectoryError
        A sample outside a limit (naming the sample, the field and the allowed range).
    ValueError
        A model without the arm's placement or gravity direction (a programming error).
    """
    lim = limits if limits is not None else TrajectoryLimits()
    name = where if where is not None else (lambda n: f"sample {n} (t = {n * traj.dt_s:.2f} s)")
    lo, hi = _pbar_range(model, lim)
    checks: list[tuple[str, Array, float, float, str]] = [
        ("alpha_deg", np.degrees(traj.alpha_rad), -lim.angle_max_deg, lim.angle_max_deg, "°"),
        ("beta_deg", np.degrees(traj.beta_rad), -lim.angle_max_deg, lim.angle_max_deg, "°"),
        ("pbar_bar", traj.pbar_bar, lo, hi, " bar"),
        ("mass_kg", traj.mass_kg, 0.0, lim.mass_max_kg, " kg"),
    ]
    for field, values, vmin, vmax, unit in checks:
        bad = np.nonzero((values < vmin - 1e-9) | (values > vmax + 1e-9))[0]
        if bad.size:
            n = int(bad[0])
            raise TrajectoryError(
                f"{name(n)}: {field} = {values[n]:.6g} outside [{vmin:g}, {vmax:g}]{unit}"
            )
    if model is None:
        return
    pmap, g_dir = _arm_maps(lim, pressure_map)
    dps = [
        static_hold_dp(model, a, b, p, m, gravity_dir=g_dir)
        for a, b, p, m in zip(
            traj.alpha_rad, traj.beta_rad, traj.pbar_bar, traj.mass_kg, strict=True
        )
    ]
    dpa, dpb = np.array(dps).reshape(-1, 2).T
    p_all = pmap(traj.pbar_bar, dpa, dpb)
    p_max = np.max(np.vstack(p_all), axis=0)
    bad = np.nonzero(p_max > lim.p_max_bar)[0]
    if bad.size:
        n = int(bad[0])
        raise TrajectoryError(
            f"{name(n)}: pressure: holding this pose needs a bellows pressure of "
            f"{p_max[n]:.3f} bar, allowed [{float(traj.pbar_bar[n]):g}, {lim.p_max_bar:g}] bar"
        )


def concatenate(trajectories: Sequence[Trajectory], tol: float = 1e-9) -> Trajectory:
    """Join trajectories end to start; the first sample of each follower is the seam and dropped.

    α, β, p̄ and m must be continuous at every seam (|jump| ≤ ``tol``) and dt equal; phases are
    shifted accordingly.
    """
    if not trajectories:
        raise TrajectoryError("concatenate needs at least one trajectory")
    first = trajectories[0]
    cols = [[first.alpha_rad], [first.beta_rad], [first.pbar_bar], [first.mass_kg]]
    phases = list(first.phases)
    n = first.n_samples
    names = ("alpha_rad", "beta_rad", "pbar_bar", "mass_kg")
    for j, tr in enumerate(trajectories[1:], start=1):
        if abs(tr.dt_s - first.dt_s) > 1e-12:
            raise TrajectoryError(f"trajectory {j}: dt_s = {tr.dt_s:g}, expected {first.dt_s:g}")
        for c, name in zip(cols, names, strict=True):
            jump = float(getattr(tr, name)[0] - c[-1][-1])
            if abs(jump) > tol:
                raise TrajectoryError(f"trajectory {j}: {name} jumps by {jump:.3g} at the seam")
            c.append(getattr(tr, name)[1:])
        phases += [Phase(p.name, max(p.start + n - 1, n), p.stop + n - 1) for p in tr.phases]
        n += tr.n_samples - 1
    a, b, p, m = (np.concatenate(c) for c in cols)
    return Trajectory(first.dt_s, a, b, p, m, tuple(phases))


def hold(
    duration_s: float,
    alpha_deg: float,
    beta_deg: float,
    pbar_bar: float,
    mass_kg: float = 0.0,
    mass_end_kg: float | None = None,
    name: str = "hold",
    *,
    dt_s: float,
) -> Trajectory:
    """Hold a pose; the assumed load may change smoothly to ``mass_end_kg`` (e.g. on release)."""
    b = _Builder(math.radians(alpha_deg), math.radians(beta_deg), pbar_bar, mass_kg, dt_s)
    return _checked(b.hold(duration_s, name, mass_end_kg).build())


def pbar_ramp(
    pbar_start_bar: float,
    pbar_end_bar: float,
    ramp_s: float,
    alpha_deg: float = 0.0,
    beta_deg: float = 0.0,
    mass_kg: float = 0.0,
    hold_before_s: float = 0.0,
    hold_after_s: float = 0.0,
    *,
    dt_s: float,
) -> Trajectory:
    """Min-jerk ramp of p̄ at held angles (phases ``hold_before``, ``pbar_ramp``, ``hold_after``)."""
    b = _Builder(math.radians(alpha_deg), math.radians(beta_deg), pbar_start_bar, mass_kg, dt_s)
    b.hold(hold_before_s, "hold_before").move(ramp_s, "pbar_ramp", [None, None, pbar_end_bar, None])
    return _checked(b.hold(hold_after_s, "hold_after").build())


def pick(
    alpha_deg: float = -30.0,
    beta_deg: float = 0.0,
    *,
    pbar_low_bar: float,
    pbar_high_bar: float,
    ramp_s: float = 0.4,
    dwell_s: float = 0.2,
    load_kg: float = 0.2,
    hold_before_s: float = 0.1,
    ramp_down: bool = True,
    dt_s: float,
) -> Trajectory:
    """Phase (I): angles held while p̄ ramps up (arm extends to the object), dwell, ramp down.

    p̄ from ``pbar_low_bar`` to ``pbar_high_bar`` [bar] (the arm's range: there is no default);
    on the paper's arm 1.0 → 1.2 bar extends the radius from 347.9 to 353.9 mm (Fig. 7). The load
    rises 0 → ``load_kg`` over the dwell (the cup adheres at the top). Phases: ``hold_before``,
    ``approach`` (ramp up), ``adhere`` (dwell), ``retract`` (ramp down, if ``ramp_down``).
    """
    b = _Builder(math.radians(alpha_deg), math.radians(beta_deg), pbar_low_bar, 0.0, dt_s)
    b.hold(hold_before_s, "hold_before").move(ramp_s, "approach", [None, None, pbar_high_bar, None])
    b.hold(dwell_s, "adhere", mass_to=load_kg)
    if ramp_down:
        b.move(ramp_s, "retract", [None, None, pbar_low_bar, None])
    return _checked(b.build())


def carry(
    alpha_start_deg: float = -30.0,
    alpha_end_deg: float = 30.0,
    beta_start_deg: float = 0.0,
    beta_end_deg: float = 0.0,
    duration_s: float = 0.6,
    lift_deg: float = 10.0,
    lift_peak: float = 0.35,
    load_kg: float = 0.2,
    hold_before_s: float = 0.1,
    hold_after_s: float = 0.2,
    *,
    pbar_bar: float,
    dt_s: float,
) -> Trajectory:
    """Phase (II): ≈ 60° in α within 0.6 s with the load; β lifts, then lowers.

    β(τ) = β_start (1 − s(τ)) + β_end s(τ) + lift·b(τ) with the min-jerk s and the bump
    :func:`lift_bump` peaking (value ``lift_deg``) at τ = ``lift_peak``: early, so the held object
    rises clear of the tray before α has moved far, and comes down as it reaches the target.
    Positive ``lift_deg`` raises the link against gravity (positive β). Phases ``hold_before``,
    ``carry``, ``hold_after``.
    """
    b = _Builder(
        math.radians(alpha_start_deg), math.radians(beta_start_deg), pbar_bar, load_kg, dt_s
    )
    b.hold(hold_before_s, "hold_before")
    targets = [math.radians(alpha_end_deg), math.radians(beta_end_deg), None, None]
    b.move(duration_s, "carry", targets, lift=math.radians(lift_deg), lift_peak=lift_peak)
    return _checked(b.hold(hold_after_s, "hold_after").build())


def return_move(
    alpha_start_deg: float = 30.0,
    alpha_end_deg: float = -30.0,
    beta_start_deg: float = 0.0,
    beta_end_deg: float = 0.0,
    duration_s: float = 0.3,
    hold_before_s: float = 0.1,
    hold_after_s: float = 0.2,
    *,
    pbar_bar: float,
    dt_s: float,
) -> Trajectory:
    """Phase (III): ≈ 60° back in α within 0.3 s without load (phase ``return``)."""
    b = _Builder(math.radians(alpha_start_deg), math.radians(beta_start_deg), pbar_bar, 0.0, dt_s)
    b.hold(hold_before_s, "hold_before")
    b.move(
        duration_s, "return", [math.radians(alpha_end_deg), math.radians(beta_end_deg), None, None]
    )
    return _checked(b.hold(hold_after_s, "hold_after").build())


def _checked(traj: Trajectory) -> Trajectory:
    check_trajectory(traj)
    return traj


__all__ = [
    "DT_S",
    "Phase",
    "Trajectory",
    "TrajectoryError",
    "TrajectoryLimits",
    "carry",
    "check_trajectory",
    "concatenate",
    "hold",
    "lift_bump",
    "min_jerk",
    "pbar_ramp",
    "pick",
    "return_move",
]
