"""Figures of ``softarm pick-and-place`` (paper Fig. 10): data in, Figure out.

Time [s] from the start of the cycle (pre-roll cut), angles [deg], p̄ [bar], load [kg].
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from softarm.model.params import AXES
from softarm.runner import RunLog

_LABEL = {"alpha": "α", "beta": "β"}


def _shade(ax: object, spans: Mapping[str, tuple[float, float]], label_y: float | None) -> None:
    for name, (t0, t1) in spans.items():
        color = "tab:red" if name == "E" else "0.85"
        alpha = 0.25 if name == "E" else 0.0
        ax.axvspan(t0, t1, color=color, alpha=alpha, lw=0)  # type: ignore[attr-defined]
        ax.axvline(t0, color="0.6", lw=0.6, ls=":")  # type: ignore[attr-defined]
        if label_y is not None:
            ax.text(  # type: ignore[attr-defined]
                (t0 + t1) / 2, label_y, f"({name})", ha="center", va="top", fontsize=9,
                transform=ax.get_xaxis_transform(),  # type: ignore[attr-defined]
            )  # fmt: skip


def cycle_figure(
    warm: RunLog,
    final: RunLog,
    spans: Mapping[str, tuple[float, float]],
    labels: Sequence[str],
    title: str,
) -> Figure:
    """Paper Fig. 10: α and β (reference, warm start, final), their errors, p̄ and the load.

    ``spans`` maps the phase groups (I, II, E, III) to (t_start, t_end) [s]; (E) is shaded.
    ``labels`` names the two trials (e.g. "iteration 0 (warm start)", "iteration 33").
    """
    fig = Figure(figsize=(11, 10.5), layout="constrained")
    axs = fig.subplots(5, 1, sharex=True, gridspec_kw={"height_ratios": [2.2, 2.2, 1.4, 1.4, 1.2]})
    colors = ("tab:orange", "tab:blue")
    for i, a in enumerate(AXES):
        ax = axs[i]
        t = final.time_s
        ax.plot(
            t, np.degrees(final.info[f"sp_{a}_rad"]), color="k", lw=1.2, ls="--", label="set point"
        )
        for log, lab, c in zip((warm, final), labels, colors, strict=True):
            ax.plot(log.time_s, np.degrees(log.measured[f"{a}_rad"]), color=c, lw=1.3, label=lab)
        ax.set_ylabel(f"{_LABEL[a]} [deg]")
        _shade(ax, spans, 0.98 if i == 0 else None)
        ax.grid(alpha=0.3)
    axs[0].legend(loc="center left", fontsize=9, ncol=1)  # free area before the carry
    ax = axs[2]
    for a, ls in zip(AXES, ("-", "--"), strict=True):
        for log, lab, c in zip((warm, final), labels, colors, strict=True):
            e = np.degrees(log.info[f"sp_{a}_rad"] - log.measured[f"{a}_rad"])
            ax.plot(log.time_s, e, color=c, ls=ls, lw=1.0, label=f"{_LABEL[a]}, {lab}")
    ax.set_ylabel("error SP − y [deg]")
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    _shade(ax, spans, None)
    ax.grid(alpha=0.3)
    # zoom on the final error so that the (E) accuracy is readable
    fe = np.concatenate(
        [np.degrees(final.info[f"sp_{a}_rad"] - final.measured[f"{a}_rad"]) for a in AXES]
    )
    fe = fe[np.isfinite(fe)]
    ax = axs[3]
    for a, ls in zip(AXES, ("-", "--"), strict=True):
        e = np.degrees(final.info[f"sp_{a}_rad"] - final.measured[f"{a}_rad"])
        ax.plot(final.time_s, e, color=colors[1], ls=ls, lw=1.0, label=f"{_LABEL[a]}, {labels[1]}")
    lim = max(0.6, 1.15 * float(np.max(np.abs(fe)))) if fe.size else 1.0
    ax.set_ylim(-lim, lim)
    for y in (-0.5, 0.5):
        ax.axhline(y, color="tab:red", lw=0.7, ls=":")
    ax.text(0.005, 0.95, "±0.5° (paper, phase E)", transform=ax.transAxes, fontsize=8,
            va="top", color="tab:red")  # fmt: skip
    ax.set_ylabel("final error [deg]")
    ax.legend(loc="upper right", fontsize=8)
    _shade(ax, spans, None)
    ax.grid(alpha=0.3)
    ax = axs[4]
    ax.plot(final.time_s, final.info["pbar_bar"], color="k", lw=1.3, label="p̄ (command)")
    ax.set_ylabel("p̄ [bar]")
    ax.set_xlabel("time in the cycle [s]")
    ax2 = ax.twinx()
    ax2.plot(final.time_s, final.info["mass_kg"], color="tab:green", lw=1.2, label="scheduled m")
    if "load_kg" in final.truth:
        ax2.plot(final.time_s, final.truth["load_kg"], color="tab:green", lw=1.0, ls=":",
                 label="load on the link (twin)")  # fmt: skip
    ax2.set_ylabel("m [kg]", color="tab:green")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8)
    _shade(ax, spans, None)
    ax.grid(alpha=0.3)
    axs[-1].set_xlim(float(final.time_s[0]), float(final.time_s[-1]))
    fig.suptitle(title)
    return fig


def convergence_figure(
    rms: Mapping[str, Sequence[float | None]],
    mx: Mapping[str, Sequence[float | None]],
    title: str,
) -> Figure:
    """RMS and max error [deg] per joint iteration and axis (log scale)."""
    fig = Figure(figsize=(9, 4.2), layout="constrained")
    axs = fig.subplots(1, 2)
    for ax, data, name in zip(axs, (rms, mx), ("RMS error", "max error"), strict=True):
        for a in AXES:
            v = np.array([np.nan if x is None else x for x in data[a]], dtype=float)
            ax.semilogy(np.arange(v.size), v, "o-", ms=3, label=_LABEL[a])
        ax.set_xlabel("joint iteration (0 = warm start)")
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(alpha=0.3, which="both")
        ax.legend()
    axs[1].axhline(0.5, color="tab:red", ls=":", lw=0.8)
    fig.suptitle(title)
    return fig
