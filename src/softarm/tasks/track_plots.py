"""Figures of ``softarm track``: pure functions, data in, :class:`~matplotlib.figure.Figure` out.

Angles in degrees, time in seconds, frequencies in Hz (as in the paper's Fig. 7).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from softarm.control.closed_loop import StabilityRow
from softarm.model.params import AXES
from softarm.tasks.tracking import TrackingResult

_LABEL = {"alpha": "α", "beta": "β"}


def tracking_figure(results: Mapping[str, TrackingResult], title: str) -> Figure:
    """Paper Fig. 7: reference vs measured α and β, one row per case (e.g. no load, with load)."""
    n = len(results)
    fig = Figure(figsize=(11, 3.2 * n + 0.6), layout="constrained")
    axs = fig.subplots(n, 2, squeeze=False, sharex=True)
    for row, (case, res) in enumerate(results.items()):
        t = res.log.time_s
        m = res.metrics()
        for col, axis in enumerate(AXES):
            ax = axs[row][col]
            ax.plot(t, np.degrees(res.log.info[f"sp_{axis}_rad"]), "k--", lw=1.2, label="reference")
            y = np.where(res.log.measured["valid"] > 0.5, res.log.measured[f"{axis}_rad"], np.nan)
            ax.plot(t, np.degrees(y), "C0", lw=1.5, label="measured")
            ax.set_title(
                f"{_LABEL[axis]}, {case}: RMS {m['rms_error_deg'][axis]:.2f}°, "
                f"max {m['max_error_deg'][axis]:.2f}°",
                fontsize=10,
            )
            ax.set_ylabel(f"{_LABEL[axis]} [°]")
            ax.grid(alpha=0.3)
            if row == n - 1:
                ax.set_xlabel("time [s]")
            if row == 0 and col == 0:
                ax.legend(loc="best", fontsize=9)
    fig.suptitle(title)
    return fig


def stability_figure(rows: Sequence[StabilityRow], delay_samples: int) -> Figure:
    """Spectral radius and phase margin over the (p̄, m) grid, per axis, lines per load."""
    fig = Figure(figsize=(11, 6.4), layout="constrained")
    axs = fig.subplots(2, 2, sharex=True)
    masses = sorted({r.mass_kg for r in rows})
    for col, axis in enumerate(AXES):
        for i, m in enumerate(masses):
            sel = sorted(
                (r for r in rows if r.axis == axis and r.mass_kg == m), key=lambda r: r.pbar_bar
            )
            p = [r.pbar_bar for r in sel]
            axs[0][col].plot(
                p, [r.max_pole_abs for r in sel], "o-", color=f"C{i}", label=f"m = {m:g} kg"
            )
            axs[1][col].plot(p, [r.phase_margin_deg for r in sel], "o-", color=f"C{i}")
        axs[0][col].axhline(1.0, color="r", lw=1, ls="--")
        axs[0][col].set_title(
            f"{_LABEL[axis]}: closed-loop spectral radius (< 1: stable)", fontsize=10
        )
        pm = [r.phase_margin_deg for r in rows if r.axis == axis]
        axs[1][col].set_ylim(min(pm) - 10.0, max(pm) + 10.0)  # no offset-zoom on tiny spreads
        axs[1][col].set_title(f"{_LABEL[axis]}: phase margin", fontsize=10)
        axs[0][col].set_ylabel("max |pole|")
        axs[1][col].set_ylabel("phase margin [°]")
        axs[1][col].set_xlabel("p̄ [bar]")
        for r in (0, 1):
            axs[r][col].grid(alpha=0.3)
    axs[0][0].legend(fontsize=9)
    fig.suptitle(
        f"Identified model, realised controller, measurement delay {delay_samples} sample(s)"
    )
    return fig


def closed_loop_figure(
    freq_hz: Mapping[str, NDArray[np.float64]],
    measured: Mapping[str, NDArray[np.complex128]],
    models: Mapping[str, Mapping[str, NDArray[np.complex128]]],
    pbar_bar: float = 1.10,
) -> Figure:
    """Bode plot of the measured closed loop (points) against the model(s) (lines), per axis.

    ``models[name][axis]`` holds each model's response at ``freq_hz[axis]``; ``pbar_bar`` [bar]
    is the p̄ of the measurement (for the title).
    """
    fig = Figure(figsize=(11, 6.4), layout="constrained")
    axs = fig.subplots(2, 2, sharex=True)
    for col, axis in enumerate(AXES):
        f = freq_hz[axis]
        axs[0][col].semilogx(
            f, 20 * np.log10(np.abs(measured[axis])), "ko", label="twin (measured)"
        )
        axs[1][col].semilogx(f, np.degrees(np.unwrap(np.angle(measured[axis]))), "ko")
        for i, (name, resp) in enumerate(models.items()):
            g = resp[axis]
            axs[0][col].semilogx(f, 20 * np.log10(np.abs(g)), "-", color=f"C{i}", label=name)
            axs[1][col].semilogx(f, np.degrees(np.unwrap(np.angle(g))), "-", color=f"C{i}")
        axs[0][col].set_title(f"{_LABEL[axis]}: reference → measured angle", fontsize=10)
        axs[0][col].set_ylabel("magnitude [dB]")
        axs[1][col].set_ylabel("phase [°]")
        axs[1][col].set_xlabel("frequency [Hz]")
        for r in (0, 1):
            axs[r][col].grid(alpha=0.3, which="both")
    axs[0][0].legend(fontsize=8)
    fig.suptitle(f"Closed-loop stepped sine at p̄ = {pbar_bar:.3g} bar, no load")
    return fig
