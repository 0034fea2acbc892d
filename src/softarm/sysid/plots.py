"""Pure plotting functions of identification results (matplotlib ``Figure``, no pyplot state).

``bode_figure``: measured points with ±2σ error bars and fitted curves, one colour per p̄ (paper
Fig. 4). Error bars: the complex standard deviation σ = √var splits as σ/√2 per component, so the
magnitude has std σ/√2 and the phase σ/(√2 |G|) [rad].

``params_figure``: η, T, d, k against p̄ with ±2σ error bars and the fitted polynomials with
their ±2σ prediction band (paper Fig. 5).

Non-finite values (a point with zero or non-finite response, a fit or polynomial that overflows
for an implausible model) are not drawn: matplotlib cannot scale an axis to NaN or inf and would
fail when the figure is saved. Each figure says in a note on the axis what was left out.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from softarm.model.lpv import PARAM_UNITS
from softarm.model.params import Axis
from softarm.sysid.pipeline import IdentificationResult

_LABELS = {"eta": "η [N·m/bar]", "T": "T [s]", "d": "d [N·m·s/rad]", "k": "k [N·m/rad]"}


def _note(ax: Any, skipped: list[str]) -> None:
    """Write which traces were left out (non-finite values) on the axis."""
    if skipped:
        ax.text(0.01, 0.02, "not drawn (non-finite values): " + ", ".join(skipped),
                transform=ax.transAxes, fontsize=7, color="C3", va="bottom")  # fmt: skip


def _drawable(g: complex, var: float) -> bool:
    return bool(np.isfinite(g) and abs(g) > 0 and np.isfinite(var) and var >= 0)


def bode_figure(result: IdentificationResult, axis: Axis, n_curve: int = 400) -> Figure:
    """Bode magnitude [dB] and phase [deg] of the points and fits of ``axis``, one colour per p̄."""
    fig = Figure(figsize=(7.5, 6.0), layout="constrained")
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    levels = sorted(result.points[axis])
    colours = [f"C{i % 10}" for i in range(len(levels))]
    skipped: list[str] = []
    for pb, col in zip(levels, colours, strict=True):
        pts = [p for p in result.points[axis][pb] if _drawable(p.G, p.var)]
        if len(pts) < len(result.points[axis][pb]):
            skipped.append(f"{len(result.points[axis][pb]) - len(pts)} point(s) at {pb:g} bar")
        if not pts:
            continue
        f = np.array([p.freq_hz for p in pts])
        g = np.array([p.G for p in pts])
        sd = np.sqrt(np.array([p.var for p in pts]) / 2.0)
        mag = np.abs(g)
        lo = 20 * np.log10(np.maximum(mag - 2 * sd, mag * 1e-3))
        hi = 20 * np.log10(mag + 2 * sd)
        mdb = 20 * np.log10(mag)
        ph = np.unwrap(np.angle(g))
        fit = result.fits[axis].get(pb)
        # Points left out of the fit (outside the model structure) are drawn hollow.
        used = np.isin(f, fit.freq_hz) if fit is not None else np.ones(f.size, dtype=bool)
        for sel, face, lab in ((used, col, f"p̄ = {pb:g} bar"), (~used, "none", None)):
            if not np.any(sel):
                continue
            ax_m.errorbar(f[sel], mdb[sel], yerr=[(mdb - lo)[sel], (hi - mdb)[sel]], fmt="o",
                          ms=4, color=col, mfc=face, capsize=2, label=lab)  # fmt: skip
            ax_p.errorbar(f[sel], np.rad2deg(ph[sel]), yerr=np.rad2deg(2 * sd / mag)[sel], fmt="o",
                          ms=4, color=col, mfc=face, capsize=2)  # fmt: skip
        if fit is not None:
            fc = np.geomspace(f.min() / 1.2, f.max() * 1.2, n_curve)
            with np.errstate(all="ignore"):
                gc = fit.frf(fc)
            if not np.all(np.isfinite(gc) & (gc != 0)):
                skipped.append(f"fit at {pb:g} bar")
                continue
            phc = np.unwrap(np.angle(gc))
            # Align the curve's phase branch with the data at the lowest frequency.
            phc += 2 * np.pi * np.round((ph[0] - np.interp(f[0], fc, phc)) / (2 * np.pi))
            ax_m.plot(fc, 20 * np.log10(np.abs(gc)), "-", color=col, lw=1.2)
            ax_p.plot(fc, np.rad2deg(phc), "-", color=col, lw=1.2)
    dropped = result.summary.get(axis, {}).get("dropped_freq_hz", [])
    if dropped:  # one frequency set per axis: shade what no level's fit used
        lab = "not fitted (outside the model structure)"
        for a in (ax_m, ax_p):
            a.axvspan(min(dropped) / 1.08, max(dropped) * 1.08, color="0.85", zorder=0,
                      label=lab if a is ax_m else None)  # fmt: skip
    _note(ax_m, skipped)
    ax_m.set_xscale("log")
    ax_m.set_ylabel("|G| [dB rad/bar]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_m.set_title(f"G_{axis}: measured (±2σ; hollow: not fitted) and fitted")
    for a in (ax_m, ax_p):
        a.grid(True, which="both", alpha=0.3)
    if levels:
        ax_m.legend(fontsize=8)
    return fig


def params_figure(result: IdentificationResult, axis: Axis, n_curve: int = 200) -> Figure:
    """η, T, d, k of ``axis`` against p̄ with ±2σ bars and the fitted polynomials (±2σ band)."""
    fig = Figure(figsize=(7.5, 5.5), layout="constrained")
    axs = fig.subplots(2, 2, sharex=True).ravel()
    levels = sorted(result.fits[axis])
    model = result.model
    for i, (ax, name) in enumerate(zip(axs, PARAM_UNITS, strict=True)):
        vals = np.array([getattr(result.fits[axis][pb].params, name) for pb in levels])
        with np.errstate(invalid="ignore"):
            sd = np.array([np.sqrt(result.fits[axis][pb].cov[i, i]) for pb in levels])
        ok = np.isfinite(vals)
        sd = np.where(np.isfinite(sd), sd, 0.0)
        skipped = [] if np.all(ok) else [f"{int(np.sum(~ok))} level fit(s)"]
        if np.any(ok):
            ax.errorbar(np.array(levels)[ok], vals[ok], yerr=2 * sd[ok], fmt="o", color="C0",
                        capsize=3, label="per-p̄ fit")  # fmt: skip
        if model is not None:
            lo, hi = model.pbar_range_bar
            pc = np.linspace(lo, hi, n_curve)
            poly = getattr(model.axis(axis), name)
            yc, sc = poly(pc), poly.std(pc)
            if np.all(np.isfinite(yc)):
                ax.plot(pc, yc, "-", color="C1", label=f"degree {poly.degree}")
                if np.all(np.isfinite(sc)):
                    ax.fill_between(pc, yc - 2 * sc, yc + 2 * sc, color="C1", alpha=0.2)
            else:
                skipped.append("polynomial")
        _note(ax, skipped)
        ax.set_ylabel(_LABELS[name])
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axs[2:]:
        ax.set_xlabel("p̄ [bar]")
    fig.suptitle(f"Parameters of G_{axis} against p̄")
    return fig
