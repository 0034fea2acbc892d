"""Figures of ``softarm learn``: pure functions, data in, :class:`~matplotlib.figure.Figure` out.

Angles in degrees, time in seconds (from the start of the task, the pre-roll is not shown),
radius in mm (paper Figs. 8 and 9).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from softarm.model.params import AXES

_LABEL = {"alpha": "α", "beta": "β"}


def _arr(v: Sequence[float | None]) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in v], dtype=float)


def iterations_figure(
    first: Mapping[str, Any],
    last: Mapping[str, Any],
    t0_s: float,
    title: str,
    with_radius: bool = False,
    with_pbar: bool = False,
) -> Figure:
    """Paper Figs. 8/9: reference, iteration 0 and the converged iteration per axis.

    ``first``/``last`` are trial records (``time_s``, ``setpoint``, ``measured`` per axis [rad],
    ``pbar_bar``, ``truth_radius_m``, ``iteration``). With ``with_radius`` a third row shows the
    commanded p̄ and the twin's *ground-truth* radius (the stack does not measure R); with
    ``with_pbar`` only the commanded p̄ (a planned stiffness path).
    """
    rows = 3 if with_radius or with_pbar else 2
    fig = Figure(figsize=(10, 2.9 * rows + 0.6), layout="constrained")
    axs = fig.subplots(rows, 1, sharex=True)
    t = np.asarray(first["time_s"], dtype=float)
    keep = t >= t0_s - 1e-9
    tt = t[keep] - t0_s
    for i, axis in enumerate(AXES):
        ax = axs[i]
        ax.plot(
            tt, np.degrees(_arr(first["setpoint"][axis]))[keep], "k--", lw=1.2, label="reference"
        )
        for rec, style in ((first, "C1"), (last, "C0")):
            y = np.degrees(_arr(rec["measured"][axis]))[keep]
            ax.plot(tt, y, style, lw=1.5, label=f"iteration {rec['iteration']}")
        ax.set_ylabel(f"{_LABEL[axis]} [°]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=9)
    if with_radius or with_pbar:
        ax = axs[2]
        p = _arr(first["pbar_bar"])[keep]
        ax.plot(tt, p, "k--", lw=1.2, label="p̄ commanded [bar]")
        ax.set_ylabel("p̄ [bar]")
        ax.grid(alpha=0.3)
        if with_radius and last.get("truth_radius_m") is not None:
            ax2 = ax.twinx()
            r = 1e3 * _arr(last["truth_radius_m"])[keep]
            ax2.plot(tt, r, "C2", lw=1.5, label="R, twin ground truth [mm]")
            ax2.set_ylabel("R (ground truth) [mm]", color="C2")
            lines = ax.get_lines() + ax2.get_lines()
            ax.legend(lines, [str(ln.get_label()) for ln in lines], loc="best", fontsize=9)
        else:
            ax.legend(loc="best", fontsize=9)
    axs[-1].set_xlabel("time from the start of the task [s]")
    fig.suptitle(title)
    return fig


def convergence_figure(
    rms: Mapping[str, Sequence[float | None]],
    mx: Mapping[str, Sequence[float | None]],
    floor: Mapping[str, float] | None,
    paper: Mapping[str, Any] | None,
    title: str,
) -> Figure:
    """RMS and max |error| per iteration on a log scale, with the floor and the paper's values."""
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    axs = fig.subplots(1, 2, sharey=True)
    for ax, data, name, key in (
        (axs[0], rms, "RMS error", "rms_error_deg"),
        (axs[1], mx, "max |error|", "max_error_deg"),
    ):
        for i, axis in enumerate(AXES):
            v = _arr(data[axis])
            ax.semilogy(np.arange(v.size), v, f"C{i}o-", ms=3, label=f"{_LABEL[axis]} (twin)")
            if floor is not None and key == "rms_error_deg":
                ax.axhline(floor[axis], color=f"C{i}", ls=":", label=f"{_LABEL[axis]} floor")
            ref = (paper or {}).get(key, {}).get(axis)
            if ref is not None:
                it = paper.get("iteration", v.size - 1) if paper else v.size - 1
                ax.semilogy(
                    [0, it], ref, f"C{i}x", ms=9, mew=2, ls="none", label=f"{_LABEL[axis]} paper"
                )
        ax.set_title(name)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="best")
    axs[0].set_ylabel("error [°]")
    fig.suptitle(title)
    return fig
