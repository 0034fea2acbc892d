"""What identification reports: parameters per level, resonances, the k(p̄) line, hold-out.

Pure functions of the identification result and the model (no cell, no files).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.model.lpv import PARAM_UNITS, LPVModel
from softarm.model.params import AXES, Axis, AxisParams
from softarm.sysid.pipeline import IdentificationResult


def delay_check(ages: list[float], delay_s: float) -> dict[str, Any]:
    """Configured measurement delay against the frame ages the backend reported."""
    if not ages:
        return {"configured_s": delay_s, "measured_mean_s": None, "consistent": None}
    mean = float(np.mean(ages))
    # 1 ms: a phase error of 360°·f·1 ms = 4° at 12 Hz, about the scatter of the points there.
    return {
        "configured_s": delay_s,
        "measured_mean_s": mean,
        "measured_std_s": float(np.std(ages)),
        "consistent": bool(abs(mean - delay_s) <= 1e-3),
    }


def resonance_hz(p: AxisParams, jj: float) -> float:
    """Frequency of the peak of |G(i2πf)| [Hz] (NaN if the response has no interior peak)."""
    from softarm.sysid import lti

    f = np.geomspace(0.01, 200.0, 20000)
    mag = np.abs(lti.frf(p, jj, 2j * np.pi * f))
    i = int(np.argmax(mag))
    return float(f[i]) if 0 < i < f.size - 1 else math.nan


def identification_metrics(result: IdentificationResult) -> dict[str, Any]:
    """Fitted parameters per p̄ with std, degrees, resonances and the linearity of k(p̄)."""
    out: dict[str, Any] = {"inertia_kg_m2": result.inertia_kg_m2, "axes": {}}
    out["transport_delay"] = result.summary.get("transport_delay")
    for ax in AXES:
        summ = result.summary[ax]
        levels = sorted(result.fits[ax])
        res = [resonance_hz(result.fits[ax][pb].params, result.inertia_kg_m2) for pb in levels]
        k = np.array([result.fits[ax][pb].params.k for pb in levels])
        pb = np.array(levels)
        coef = np.polyfit(pb, k, 1)
        ss_res = float(np.sum((k - np.polyval(coef, pb)) ** 2))
        ss_tot = float(np.sum((k - k.mean()) ** 2))
        out["axes"][ax] = {
            "levels": summ["levels"],
            "degrees": summ.get("degrees"),
            "warnings": summ.get("warnings", []),
            "model_error_rel": summ.get("model_error_rel"),
            "dropped_freq_hz": summ.get("dropped_freq_hz", []),
            "pbar_bar": levels,
            "resonance_hz": res,
            "resonance_increasing": bool(np.all(np.diff(res) > 0)),
            "k_linear_r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan,
            "k_line": {"slope_nm_rad_per_bar": float(coef[0]), "intercept_nm_rad": float(coef[1])},
            "units": PARAM_UNITS,
        }
    return out


def frf_draws(
    model: LPVModel, axis: Axis, f: NDArray[np.float64], pbar: float, seed: int, n: int = 400
) -> NDArray[np.complex128]:
    """Monte-Carlo draws of G(i2πf) from the polynomial coefficient covariances (each parameter
    drawn independently: cross-parameter correlations are not stored in the model)."""
    rng = np.random.default_rng(seed)
    am = model.axis(axis)
    vals: dict[str, NDArray[np.float64]] = {}
    for name in PARAM_UNITS:
        poly = getattr(am, name)
        c = np.array(poly.coeffs)
        cov = np.zeros((c.size, c.size)) if poly.cov is None else np.array(poly.cov)
        draws = rng.multivariate_normal(c, cov, size=n, method="eigh")
        vals[name] = np.asarray(np.polynomial.polynomial.polyval(pbar, draws.T), dtype=float)
    s = 2j * np.pi * np.asarray(f)[None, :]
    jj = model.inertia(0.0)
    eta, tt, d, k = (vals[n][:, None] for n in ("eta", "T", "d", "k"))
    return np.asarray(eta / ((tt * s + 1) * (jj * s**2 + d * s + k)), dtype=complex)


def holdout_figure(pts: dict[Axis, Any], model: LPVModel, pbar: float) -> Any:
    """Hold-out: measured points (±2σ) against the model's prediction, and the relative error."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 8), layout="constrained")
    axs = fig.subplots(3, 2, sharex=True)
    for j, ax in enumerate(AXES):
        f = np.array([p.freq_hz for p in pts[ax]])
        g = np.array([p.G for p in pts[ax]])
        sd = np.sqrt(np.array([p.var for p in pts[ax]]))
        fc = np.geomspace(f.min() / 1.2, f.max() * 1.2, 400)
        gc = model.frf(ax, fc, pbar)
        gm = model.frf(ax, f, pbar)
        axs[0, j].errorbar(
            f, np.abs(g), yerr=2 * sd / math.sqrt(2), fmt="o", ms=4, capsize=2, label="measured ±2σ"
        )
        axs[0, j].plot(fc, np.abs(gc), "-", label="LPV model")
        axs[0, j].set_yscale("log")
        axs[0, j].set_ylabel("|G| [rad/bar]")
        axs[0, j].set_title(f"G_{ax} hold-out at p̄ = {pbar:g} bar")
        axs[0, j].legend(fontsize=8)
        ph = np.degrees(np.unwrap(np.angle(g)))
        phc = np.degrees(np.unwrap(np.angle(gc)))
        axs[1, j].errorbar(
            f, ph, yerr=np.degrees(2 * sd / math.sqrt(2) / np.abs(g)), fmt="o", ms=4, capsize=2
        )
        axs[1, j].plot(fc, phc, "-")
        axs[1, j].set_ylabel("phase [deg]")
        axs[2, j].plot(f, 100 * np.abs(g - gm) / np.abs(gm), "o-", label="|Ĝ − G| / |G|")
        axs[2, j].plot(f, 100 * 2 * sd / np.abs(g), "k--", lw=1, label="measurement 2σ")
        axs[2, j].set_yscale("log")
        axs[2, j].set_ylabel("relative error [%] (log)")
        axs[2, j].set_xlabel("frequency [Hz]")
        axs[2, j].legend(fontsize=8)
        for a in axs[:, j]:
            a.set_xscale("log")
            a.grid(True, which="both", alpha=0.3)
    return fig
