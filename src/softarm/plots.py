"""Pure plotting functions: data in, :class:`matplotlib.figure.Figure` out (no pyplot state).

Figures are saved by :func:`save_figure` (PNG, 150 dpi). Angles are shown in degrees and
pressures in bar, as in the paper.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from softarm.results import atomic_write_bytes
from softarm.runner import RunLog


def save_figure(fig: Figure, path: Path, dpi: int = 150) -> None:
    """Save ``fig`` as PNG atomically."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    atomic_write_bytes(Path(path), buf.getvalue())


def lissajous_figure(log: RunLog, metrics: dict[str, Any], steps_per_period: int) -> Figure:
    """Paper Fig. 3: input path in (Δp_α, Δp_β) beside the angle path in (α, β)."""
    fig = Figure(figsize=(10, 4.6))
    ax1, ax2 = fig.subplots(1, 2)
    dpa = log.info["dp_alpha_bar"]
    dpb = log.info["dp_beta_bar"]
    ax1.plot(dpa, dpb, color="tab:blue", lw=1.2)
    ax1.set_xlabel(r"$\Delta p_\alpha$ [bar]")
    ax1.set_ylabel(r"$\Delta p_\beta$ [bar]")
    ax1.set_title(rf"Delta Representation input ($\bar p$ = {metrics['pbar_bar']:.2f} bar)")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.grid(alpha=0.3)
    paths = metrics["paths_deg"]
    cmap = [f"C{i % 10}" for i in range(len(paths))]
    for i, pth in enumerate(paths):
        ax2.plot(pth[:, 0], pth[:, 1], color=cmap[i], lw=0.9, alpha=0.8, label=f"period {i + 1}")
    ax2.set_xlabel(r"$\alpha$ [deg]")
    ax2.set_ylabel(r"$\beta$ [deg]")
    cc = metrics["cross_coupling"]
    rep = metrics["repeatability_deg"]
    ax2.set_title(
        "Measured angles (no angle control)\n"
        rf"coupling $\alpha\leftarrow\Delta p_\beta$ {100 * cc['alpha_from_beta']:.1f} %, "
        rf"$\beta\leftarrow\Delta p_\alpha$ {100 * cc['beta_from_alpha']:.1f} %; "
        f"repeat. RMS {rep['rms']:.2f}°",
        fontsize=9,
    )
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def time_series_figure(log: RunLog, title: str = "") -> Figure:
    """Measured angles and bellows pressures against time."""
    fig = Figure(figsize=(10, 5.5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    t = log.time_s
    ax1.plot(t, np.degrees(log.measured["alpha_rad"]), label=r"$\alpha$ measured")
    ax1.plot(t, np.degrees(log.measured["beta_rad"]), label=r"$\beta$ measured")
    ax1.set_ylabel("angle [deg]")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    if title:
        ax1.set_title(title)
    sp = log.command["p_sp_bar"]
    pm = log.measured["p_bar"]
    for i, name in enumerate("ABC"):
        ax2.plot(t, sp[:, i], color=f"C{i}", lw=0.8, ls="--", label=f"$p_{name}$ setpoint")
        ax2.plot(t, pm[:, i], color=f"C{i}", lw=1.0, label=f"$p_{name}$ measured")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("pressure [bar gauge]")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    return fig
