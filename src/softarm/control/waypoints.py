"""User trajectories from waypoints (YAML, TOML or JSON files, or dicts), validated.

Each waypoint has ``alpha_deg``, ``beta_deg``, ``pbar_bar``, either ``t_s`` (absolute time of
arrival) or ``duration_s`` (transition time from the previous waypoint), and optionally
``mass_kg`` and ``hold_s``. Transitions are minimum-jerk; the result is checked like the
built-in trajectories (angle range, pressure limits, timing). Errors raise
:class:`~softarm.control.trajectories.TrajectoryError` naming the waypoint index, the field and
the allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from softarm import fileload
from softarm.control.feedback import LPVModelLike
from softarm.control.trajectories import (
    DT_S,
    PressureMap,
    Trajectory,
    TrajectoryError,
    TrajectoryLimits,
    _Builder,
    _pbar_range,
    _steps,
    check_trajectory,
)

_WAYPOINT_KEYS = {"t_s", "duration_s", "alpha_deg", "beta_deg", "pbar_bar", "mass_kg", "hold_s"}


def _num(wp: Mapping[str, Any], key: str, i: int, lo: float, hi: float, unit: str) -> float:
    v = wp[key]
    try:
        f = float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan
    except OverflowError:
        f = math.nan
    if not math.isfinite(f):
        raise TrajectoryError(f"waypoint {i}: {key} must be a finite number, got {v!r:.40}")
    if not lo <= f <= hi:
        raise TrajectoryError(f"waypoint {i}: {key} = {f!r} outside [{lo:g}, {hi:g}]{unit}")
    return f


def from_waypoints(
    waypoints: Sequence[Mapping[str, Any]] | Mapping[str, Any],
    model: LPVModelLike | None = None,
    limits: TrajectoryLimits | None = None,
    dt_s: float = DT_S,
    pressure_map: PressureMap | None = None,
) -> Trajectory:
    """Trajectory through waypoints, min-jerk in α, β, p̄ and m between them.

    Each waypoint has ``alpha_deg``, ``beta_deg``, ``pbar_bar``, optional ``mass_kg`` (default:
    the previous one, 0 for the first) and ``hold_s`` (hold after arrival, default 0), and — except
    the first, which is the start pose at t = 0 — exactly one of ``t_s`` (arrival time [s], after
    the previous waypoint's hold) or ``duration_s`` (transition time [s]). Times are multiples of
    ``dt_s``. Phases ``move_i`` and ``hold_i`` are named after the waypoint index. Also accepts a
    mapping ``{"waypoints": [...]}``. With a model, the static pressure of every sample is checked.

    Raises
    ------
    TrajectoryError
        Naming the waypoint index, the field and the allowed range.
    """
    lim = limits if limits is not None else TrajectoryLimits()
    if isinstance(waypoints, Mapping):
        extra = set(waypoints) - {"waypoints"}
        if extra:
            raise TrajectoryError(f"unknown top-level keys {sorted(map(str, extra))}")
        if "waypoints" not in waypoints:
            raise TrajectoryError("missing top-level key 'waypoints'")
        waypoints = waypoints["waypoints"]
    if isinstance(waypoints, str | bytes) or not isinstance(waypoints, Sequence) or not waypoints:
        raise TrajectoryError("waypoints must be a non-empty list of mappings")
    amax, (plo, phi), tmax = lim.angle_max_deg, _pbar_range(model, lim), lim.max_duration_s
    builder: _Builder | None = None
    seg_of_sample: list[int] = [0]
    for i, wp in enumerate(waypoints):
        if not isinstance(wp, Mapping):
            raise TrajectoryError(f"waypoint {i}: must be a mapping, got {type(wp).__name__}")
        unknown = set(wp) - _WAYPOINT_KEYS
        if unknown:
            raise TrajectoryError(
                f"waypoint {i}: unknown field(s) {sorted(map(str, unknown))}; "
                f"allowed {sorted(_WAYPOINT_KEYS)}"
            )
        for key in ("alpha_deg", "beta_deg", "pbar_bar"):
            if key not in wp:
                raise TrajectoryError(f"waypoint {i}: missing required field {key}")
        alpha = _num(wp, "alpha_deg", i, -amax, amax, "°")
        beta = _num(wp, "beta_deg", i, -amax, amax, "°")
        pbar = _num(wp, "pbar_bar", i, plo, phi, " bar")
        mass = None if "mass_kg" not in wp else _num(wp, "mass_kg", i, 0.0, lim.mass_max_kg, " kg")
        hold = 0.0 if "hold_s" not in wp else _num(wp, "hold_s", i, 0.0, tmax, " s")
        targets = [math.radians(alpha), math.radians(beta), pbar, mass]
        if builder is None:
            for key in ("t_s", "duration_s"):
                if key in wp:  # the first waypoint is the start pose at t = 0
                    _num(wp, key, i, 0.0, 0.0, " s (the first waypoint is the start at t = 0)")
            mass0 = mass if mass is not None else 0.0
            builder = _Builder(math.radians(alpha), math.radians(beta), pbar, mass0, dt_s)
        else:
            if ("t_s" in wp) == ("duration_s" in wp):
                raise TrajectoryError(f"waypoint {i}: exactly one of t_s or duration_s is required")
            t_end = (builder.n - 1) * dt_s
            if "t_s" in wp:
                after = f" s (the previous waypoint ends at t = {t_end:g} s)"
                duration = _num(wp, "t_s", i, t_end + dt_s - 1e-9, tmax, after) - t_end
            else:
                duration = _num(wp, "duration_s", i, dt_s - 1e-9, tmax, " s")
            key = "t_s" if "t_s" in wp else "duration_s"
            _steps(duration, dt_s, f"waypoint {i}: {key} (transition of {duration:.6g} s)")
            n0 = builder.n
            builder.move(duration, f"move_{i}", targets)
            seg_of_sample += [i] * (builder.n - n0)
        _steps(hold, dt_s, f"waypoint {i}: hold_s")
        n0 = builder.n
        builder.hold(hold, f"hold_{i}")
        seg_of_sample += [i] * (builder.n - n0)
        t_end = (builder.n - 1) * dt_s
        if t_end > tmax + 1e-9:
            raise TrajectoryError(f"waypoint {i}: total duration {t_end:g} s exceeds {tmax:g} s")
    assert builder is not None
    traj = builder.build()
    check_trajectory(
        traj, model, lim, pressure_map, where=lambda n: f"waypoint {seg_of_sample[n]} (sample {n})"
    )
    return traj


def load_waypoints(path: str | Path) -> Any:
    """Read a waypoint file (.yaml/.yml, .toml, .json) into plain data for :func:`from_waypoints`.

    TOML needs the table form ``[[waypoints]]``; YAML and JSON may also hold a bare list. Read
    strictly by :func:`softarm.fileload.load_file`: UTF-8 (a BOM is accepted), at most 8 MiB, a
    nesting limit, no duplicate keys, no NaN/Infinity in JSON and no YAML-1.1-only numbers such
    as ``1_0``; every failure is a one-line :class:`TrajectoryError` naming the file.
    """
    try:
        return fileload.load_file(path, ("yaml", "json", "toml"))
    except fileload.FileLoadError as exc:
        raise TrajectoryError(f"{exc.source}: cannot parse: {exc.detail}{exc.at}") from None


def load_trajectory(path: str | Path, **kwargs: Any) -> Trajectory:
    """:func:`load_waypoints` then :func:`from_waypoints` (keyword arguments passed on).

    A waypoint error is prefixed with the file: ``FILE: waypoint 2: alpha_deg ...``.
    """
    data = load_waypoints(path)
    try:
        return from_waypoints(data, **kwargs)
    except TrajectoryError as exc:
        raise TrajectoryError(f"{path}: {exc}") from None
