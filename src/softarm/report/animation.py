"""Paper Fig. 11 from saved signals: the arm during the final pick-and-place cycle.

Drawn only from the truth channels of ``joint/final_cycle.h5`` (``alpha_rad``, ``beta_rad``,
``tip_alpha_rad``, ``tip_beta_rad``, ``radius_m``, ``attached``) and the scene of the run's
configuration (``twin.scene``). Frame: x up (gravity along −x), the link points along
n = (sin β, −cos β sin α, cos β cos α) from the pivot at the origin; the tip is at R·n.

Three views: from ahead of the arm (y, x), from the side (z, x) and from above (y, z), each
oriented as the viewer sees it.
The object is drawn at the tip while ``attached``; before the first attachment it sits in the
tray at the pick location and after the release in the box (schematic: the object's flight is
not recorded).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from softarm.runner import RunLog

OBJECT_HALF_M = 0.02  # drawing size of the object (the twin's object is a 40 mm cube)
LINK_COLOR = "#1f4e79"
OBJECT_COLOR = "#d9822b"
SCENE_COLOR = "#7f7f7f"


def link_direction(alpha: Any, beta: Any) -> NDArray[np.float64]:
    """Unit vector(s) n = (sin β, −cos β sin α, cos β cos α) of the link (x up).

    Parameters
    ----------
    alpha, beta : float or array
        Euler angles [rad].

    Returns
    -------
    ndarray, shape (..., 3)
    """
    a, b = np.broadcast_arrays(np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float))
    return np.stack([np.sin(b), -np.cos(b) * np.sin(a), np.cos(b) * np.cos(a)], axis=-1)


@dataclass(frozen=True)
class SceneGeometry:
    """Pick and place locations from ``twin.scene`` (angles in degrees, lengths in m)."""

    pick_alpha_deg: float
    pick_beta_deg: float
    place_alpha_deg: float
    place_beta_deg: float
    object_face_radius_m: float
    tray_halfwidth_deg: float
    tray_rim_deg: float
    box_drop_m: float
    box_halfwidth_m: float
    radius_m: float

    @classmethod
    def from_config(cls, config: dict[str, Any] | None) -> SceneGeometry | None:
        """Read ``twin.scene`` (and ``twin.mechanics.radius_m``); ``None`` if not recorded."""
        twin = (config or {}).get("twin") or {}
        scene, mech = twin.get("scene"), twin.get("mechanics") or {}
        if not isinstance(scene, dict):
            return None
        try:
            face = float(scene["object_face_radius_m"])
            return cls(
                pick_alpha_deg=float(scene["pick_alpha_deg"]),
                pick_beta_deg=float(scene["pick_beta_deg"]),
                place_alpha_deg=float(scene["place_alpha_deg"]),
                place_beta_deg=float(scene["place_beta_deg"]),
                object_face_radius_m=face,
                tray_halfwidth_deg=float(scene.get("tray_halfwidth_deg", 12.0)),
                tray_rim_deg=float(scene.get("tray_rim_deg", 5.0)),
                box_drop_m=float(scene["box_drop_m"]),
                box_halfwidth_m=float(scene["box_halfwidth_m"]),
                radius_m=float(mech.get("radius_m", face)),
            )
        except (KeyError, TypeError, ValueError):
            return None

    def box_centre(self) -> NDArray[np.float64]:
        """Centre of the box opening: below the tip at the place pose by ``box_drop_m``."""
        a, b = math.radians(self.place_alpha_deg), math.radians(self.place_beta_deg)
        return self.radius_m * link_direction(a, b) - np.array([self.box_drop_m, 0.0, 0.0])

    def object_in_tray(self) -> NDArray[np.float64]:
        """Centre of the object resting in the tray (its face at ``object_face_radius_m``)."""
        a, b = math.radians(self.pick_alpha_deg), math.radians(self.pick_beta_deg)
        return (self.object_face_radius_m + OBJECT_HALF_M) * link_direction(a, b)


@dataclass(frozen=True)
class ArmState:
    """The arm at one instant (angles in rad, radius in m)."""

    time_s: float
    alpha: float
    beta: float
    radius_m: float
    attached: bool
    phase: str  # "before pick", "holding" or "released"


def state_at(log: RunLog, t: float) -> ArmState:
    """The truth state of ``log`` at time ``t`` (angles and radius interpolated linearly, tip
    angles preferred; ``attached`` from the last sample at or before ``t``).

    Parameters
    ----------
    log : RunLog
        Signals with truth channels (``radius_m`` and ``alpha_rad``/``beta_rad`` at least).
    t : float
        Time [s], clamped to the log.
    """
    tr = log.truth
    ts = np.asarray(log.time_s, dtype=float)
    t = float(np.clip(t, ts[0], ts[-1]))
    i = int(np.clip(np.searchsorted(ts, t + 1e-9, side="right") - 1, 0, ts.size - 1))

    def at(name: str, fallback: str) -> float:
        return float(np.interp(t, ts, np.asarray(tr.get(name, tr[fallback]), dtype=float)))

    att = np.nan_to_num(np.asarray(tr.get("attached", np.zeros(ts.size)), dtype=float)) > 0.5
    if att[i]:
        phase = "holding"
    else:
        phase = "released" if att[: i + 1].any() else "before pick"
    return ArmState(
        t,
        at("tip_alpha_rad", "alpha_rad"),
        at("tip_beta_rad", "beta_rad"),
        at("radius_m", "radius_m"),
        bool(att[i]),
        phase,
    )


@dataclass(frozen=True)
class View:
    """A projection: image axes are world components ``h`` and ``v``; flips keep it right-handed
    as seen by the viewer."""

    name: str
    h: int
    v: int
    flip_h: bool
    flip_v: bool
    h_label: str
    v_label: str


VIEWS = (
    View("front view (from ahead of the arm)", 1, 0, True, False, "y [m]", "x, up [m]"),
    View("side view", 2, 0, False, False, "z, forward [m]", "x, up [m]"),
    View("top view", 1, 2, True, True, "y [m]", "z, forward [m]"),
)


def _hull(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convex hull of 2-D points (monotone chain), closed polygon."""
    p = sorted({(round(float(a), 9), round(float(b), 9)) for a, b in pts})
    if len(p) < 3:
        return np.asarray(p + p[:1], dtype=float)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for q in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (q[1] - ay) - (by - ay) * (q[0] - ax) > 0:
                    break
                out.pop()
            out.append(q)
        return out

    lower, upper = half(p), half(p[::-1])
    ring = lower[:-1] + upper[:-1]
    return np.asarray([*ring, ring[0]], dtype=float)


def _cube(centre: NDArray[np.float64], half: float) -> NDArray[np.float64]:
    s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    return np.asarray(centre + half * s)


def _tray_points(scene: SceneGeometry) -> NDArray[np.float64]:
    """Corners of the tray: α ± half-width, from below the object up to the rim, one object deep
    behind the object's face."""
    a = np.radians(scene.pick_alpha_deg + np.linspace(-1, 1, 13) * scene.tray_halfwidth_deg)
    low = math.radians(scene.pick_beta_deg) - 2 * OBJECT_HALF_M / scene.object_face_radius_m
    rim = math.radians(scene.pick_beta_deg + scene.tray_rim_deg)
    pts = [
        r * link_direction(a, b)
        for r in (scene.object_face_radius_m, scene.object_face_radius_m + 2 * OBJECT_HALF_M)
        for b in (low, rim)
    ]
    return np.concatenate(pts)


def _box_points(scene: SceneGeometry) -> NDArray[np.float64]:
    c, h = scene.box_centre(), scene.box_halfwidth_m
    return _cube(c - np.array([h, 0.0, 0.0]), h)


def _poly(ax: Axes, view: View, pts: NDArray[np.float64], **kw: Any) -> NDArray[np.float64]:
    ring = _hull(pts[:, [view.h, view.v]])
    ax.fill(ring[:, 0], ring[:, 1], **kw)
    return ring


def _setup_axis(ax: Axes, view: View, title: str | None) -> None:
    lim = {0: (-0.28, 0.22), 1: (-0.28, 0.28), 2: (-0.05, 0.45)}
    ax.set_xlim(*lim[view.h][:: -1 if view.flip_h else 1])
    ax.set_ylim(*lim[view.v][:: -1 if view.flip_v else 1])
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel(view.h_label, fontsize=7, labelpad=1)
    ax.set_ylabel(view.v_label, fontsize=7, labelpad=1)
    ax.tick_params(labelsize=6)
    ax.text(0.02, 0.03, view.name, transform=ax.transAxes, fontsize=7, color="0.35")
    if title:
        ax.set_title(title, fontsize=9)


def _object_centre(state: ArmState, scene: SceneGeometry | None) -> NDArray[np.float64] | None:
    if state.attached:
        return (state.radius_m + OBJECT_HALF_M) * link_direction(state.alpha, state.beta)
    if scene is None:
        return None
    if state.phase == "before pick":
        return scene.object_in_tray()
    c = scene.box_centre()  # released: resting on the floor of the box (schematic)
    return c - np.array([2 * scene.box_halfwidth_m - OBJECT_HALF_M, 0.0, 0.0])


def draw_scene(axes: Sequence[Axes], scene: SceneGeometry | None) -> None:
    """Clear ``axes`` (one per view of :data:`VIEWS`) and draw the static parts: axes, tray,
    box and the pivot."""
    for ax, view in zip(axes, VIEWS, strict=True):
        ax.cla()
        _setup_axis(ax, view, None)
        ax.plot([0], [0], "o", color="k", ms=4, zorder=4)
        if scene is None:
            continue
        ring = _poly(ax, view, _tray_points(scene), color=SCENE_COLOR, alpha=0.35, lw=0)
        ax.annotate(
            "tray",
            (ring[:, 0].mean(), ring[:, 1].max()),
            fontsize=6,
            color="0.3",
            ha="center",
            va="bottom",
        )
        ring = _poly(ax, view, _box_points(scene), facecolor="none", edgecolor=SCENE_COLOR, lw=1.3)
        ax.annotate(
            "box",
            (ring[:, 0].mean(), ring[:, 1].min()),
            fontsize=6,
            color="0.3",
            ha="center",
            va="top",
        )


def draw_arm(axes: Sequence[Axes], state: ArmState, scene: SceneGeometry | None) -> list[Any]:
    """Draw the moving parts at ``state`` (link, tip, object, time in the first title).

    Returns the artists added, so that an animation can remove them for the next frame.
    """
    tip = state.radius_m * link_direction(state.alpha, state.beta)
    obj = _object_centre(state, scene)
    artists: list[Any] = []
    for ax, view in zip(axes, VIEWS, strict=True):
        artists += ax.plot(
            [0, tip[view.h]],
            [0, tip[view.v]],
            color=LINK_COLOR,
            lw=3,
            solid_capstyle="round",
            zorder=3,
        )
        if obj is not None:
            ring = _hull(_cube(obj, OBJECT_HALF_M)[:, [view.h, view.v]])
            artists += ax.fill(ring[:, 0], ring[:, 1], color=OBJECT_COLOR, lw=0, zorder=3)
        artists += ax.plot([tip[view.h]], [tip[view.v]], "o", color=LINK_COLOR, ms=3, zorder=5)
    axes[0].set_title(f"t = {state.time_s:.2f} s · {state.phase}", fontsize=9)
    return artists


def draw_state(axes: Sequence[Axes], state: ArmState, scene: SceneGeometry | None) -> None:
    """Draw the scene and the arm at ``state``, one axes per view of :data:`VIEWS`.

    Parameters
    ----------
    axes : sequence of Axes
        One per view (front, side, top); each is cleared first.
    state : ArmState
        The instant to draw.
    scene : SceneGeometry or None
        Tray and box; ``None`` draws the arm alone (scene not in this run).
    """
    draw_scene(axes, scene)
    draw_arm(axes, state, scene)


def sequence_figure(log: RunLog, scene: SceneGeometry | None, times_s: Sequence[float]) -> Figure:
    """Image sequence: one column per instant of ``times_s``; rows = front, side, top view.

    Parameters
    ----------
    log : RunLog
        The final cycle with truth channels.
    scene : SceneGeometry or None
        Tray and box locations.
    times_s : sequence of float
        Instants to show (the paper's Fig. 11 uses 0.00, 1.02, 1.57, 1.89 s).

    Returns
    -------
    Figure
    """
    fig = Figure(figsize=(2.9 * len(times_s), 8.6), layout="constrained")
    axes = fig.subplots(len(VIEWS), len(times_s), squeeze=False)
    for k, t in enumerate(times_s):
        draw_state(list(axes[:, k]), state_at(log, t), scene)
    fig.suptitle("Final pick-and-place cycle, drawn from the twin's truth signals", fontsize=10)
    return fig


def _frame_axes() -> tuple[Figure, Sequence[Axes]]:
    fig = Figure(figsize=(9.0, 3.4), dpi=100)
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.13, top=0.9, wspace=0.3)
    return fig, list(fig.subplots(1, len(VIEWS)))


def frame_figure(log: RunLog, scene: SceneGeometry | None, t: float) -> Figure:
    """One animation frame at time ``t``: the three views side by side."""
    fig, axes = _frame_axes()
    draw_state(axes, state_at(log, t), scene)
    return fig


def frame_times(log: RunLog, fps: float) -> NDArray[np.float64]:
    """Frame instants at ``fps`` over the whole log."""
    ts = np.asarray(log.time_s, dtype=float)
    if ts.size == 0:
        return np.zeros(0)
    return np.arange(ts[0], ts[-1] + 1e-9, 1.0 / fps)


def animation_frames(log: RunLog, scene: SceneGeometry | None, fps: float = 12.5) -> Iterator[Any]:
    """PIL images of the cycle at ``fps`` (one figure redrawn, not one per frame)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    fig, axes = _frame_axes()
    canvas = FigureCanvasAgg(fig)
    draw_scene(axes, scene)
    moving: list[Any] = []
    for t in frame_times(log, fps):
        for artist in moving:
            artist.remove()
        moving = draw_arm(axes, state_at(log, float(t)), scene)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        img = Image.fromarray(rgba[..., :3].copy())
        yield img.convert("P", palette=Image.Palette.ADAPTIVE)


def save_animation(log: RunLog, scene: SceneGeometry | None, path: Path, fps: float = 12.5) -> int:
    """Write the cycle as an animated GIF (real time, looping); returns the number of frames."""
    from softarm.results import atomic_write_bytes

    frames = list(animation_frames(log, scene, fps))
    if not frames:
        raise ValueError("the final cycle has no samples")
    buf = io.BytesIO()
    frames[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=round(1000 / fps),
        loop=0,
        optimize=True,
    )
    atomic_write_bytes(Path(path), buf.getvalue())
    return len(frames)
