"""The object's mass in a run (docs/mass_estimation.md): ``figures/mass.png`` and a summary.

Left: the estimate m̂ ± σ and the scheduled load m̃ over the final joint cycle
(``joint/final_cycle.h5``, the policy's logged values), beside the load the twin's truth says
hangs on the cup (where recorded). Right: per trial of ``trials/manifest.jsonl``, the
estimate's error at the start of the ejection against the true mass (the score's truth), marked
by success, with the acceptance band max(10 %, 15 g).
"""

from __future__ import annotations

from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from softarm.report.rundir import RunData

FIGURE = "figures/mass.png"
REL_TOL, ABS_TOL_KG = 0.10, 0.015  # the acceptance band: within 10 % or 15 g, the larger


def mass_rows(trials: list[dict[str, Any]] | None) -> list[dict[str, Any]]:
    """(true mass, estimate at the ejection, success, cause, time to converge) per trial that
    has both a truth and an estimate."""
    out = []
    for t in trials or []:
        truth, est = t.get("truth") or {}, t.get("mass") or {}
        m, e = truth.get("object_mass_kg"), est.get("estimate_at_eject_kg")
        if m is None or e is None:
            continue
        out.append(
            {
                "true_kg": float(m),
                "estimate_kg": float(e),
                "error_kg": float(e) - float(m),
                "within": abs(float(e) - float(m)) <= max(REL_TOL * float(m), ABS_TOL_KG),
                "success": bool(t.get("success")),
                "cause": t.get("cause"),
                "converge_s": est.get("time_to_converge_s"),
            }
        )
    return out


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts over ``rows``: trials, successes, within the band, convergence time [s]."""
    conv = [r["converge_s"] for r in rows if r["converge_s"] is not None]
    return {
        "trials": len(rows),
        "successes": sum(r["success"] for r in rows),
        "within_tolerance": sum(r["within"] for r in rows),
        "max_abs_error_rel": max((abs(r["error_kg"]) / r["true_kg"] for r in rows), default=None),
        "converge_s_median": float(np.median(conv)) if conv else None,
        "converge_s_max": max(conv) if conv else None,
        "not_converged": len(rows) - len(conv),
    }


def mass_known(run: RunData) -> bool:
    """True when the stack was told the object's mass (no ``pick_and_place.object_mass_prior_kg``
    in the run's config): the estimator then runs uncalibrated and only logged, never used, so
    its figures would show an estimate nobody relies on."""
    pp = (run.config or {}).get("pick_and_place")
    return isinstance(pp, dict) and pp.get("object_mass_prior_kg") is None


def make_mass_figure(run: RunData) -> Path | None:
    """Write ``figures/mass.png`` (module docstring); None if the run has no mass estimates or
    the mass was known (:func:`mass_known`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from softarm.plots import save_figure

    if mass_known(run):
        return None
    rows = mass_rows(run.trials)
    log = run.final_cycle()
    has_log = log is not None and "mass_est_kg" in log.info
    if not rows and not has_log:
        return None
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    if has_log:
        assert log is not None
        t, m = log.time_s, np.asarray(log.info["mass_est_kg"])
        s = np.asarray(log.info.get("mass_sigma_kg", np.zeros_like(m)))
        ax0.fill_between(t, m - s, m + s, color="C0", alpha=0.25, label="m̂ ± σ")
        ax0.plot(t, m, color="C0", label="estimate m̂")
        if "mass_sched_kg" in log.info:
            ax0.plot(t, log.info["mass_sched_kg"], "C1--", label="scheduled m̃")
        if "load_kg" in log.truth:
            ax0.plot(t, log.truth["load_kg"], "k:", label="on the cup (twin truth)")
        ax0.legend(fontsize=8)
    ax0.set(xlabel="time in the final joint cycle [s]", ylabel="mass [kg]")
    ax0.set_title("estimate over the cycle", fontsize=10)
    if rows:
        x = np.array([r["true_kg"] for r in rows])
        e = np.array([100 * r["error_kg"] / r["true_kg"] for r in rows])
        ok = np.array([r["success"] for r in rows])
        ax1.scatter(x[ok], e[ok], s=14, c="C2", label=f"success ({ok.sum()})")
        ax1.scatter(x[~ok], e[~ok], s=30, c="C3", marker="x", label=f"failure ({(~ok).sum()})")
        xs = np.linspace(min(x.min(), 0.05), max(x.max(), 0.35), 100)
        band = 100 * np.maximum(REL_TOL, ABS_TOL_KG / xs)
        ax1.plot(xs, band, "k--", lw=0.8, label="max(10 %, 15 g)")
        ax1.plot(xs, -band, "k--", lw=0.8)
        out = int(np.sum(np.abs(e) > 40))
        ax1.set_ylim(-40, 40)
        if out:  # e.g. a trial without a seal (no object, m̂ = 0: −100 %)
            ax1.text(0.02, 0.02, f"{out} off the scale", transform=ax1.transAxes, fontsize=8)
        ax1.legend(fontsize=8)
    ax1.set(xlabel="true mass [kg]", ylabel="estimate error at the ejection [%]")
    ax1.set_title("trials: estimate error and success against mass", fontsize=10)
    fig.tight_layout()
    path = run.root / FIGURE
    save_figure(fig, path, dpi=110)
    return path


def mass_html(run: RunData, image: str | None) -> str:
    """The report's section on the object's mass ('' if the run has no estimates)."""
    rows = mass_rows(run.trials)
    if mass_known(run) or (not rows and image is None):
        return ""
    s = summary(rows)
    fails: dict[str, int] = {}
    for r in rows:
        if not r["success"]:
            fails[str(r["cause"])] = fails.get(str(r["cause"]), 0) + 1
    text = (
        f"{s['successes']} of {s['trials']} trials succeeded (failures: {fails or 'none'}); "
        f"estimate at the start of the ejection within max(10 %, 15 g) of the truth on "
        f"{s['within_tolerance']} of {s['trials']}; time to converge after the seal "
        f"(σ ≤ 10 % of m̂): median {s['converge_s_median']} s, max {s['converge_s_max']} s."
    )
    img = f'<img src="{image}" alt="mass estimate" style="max-width:100%">' if image else ""
    return f"<h2>Object mass</h2>\n<p>{escape(text)}</p>\n{img}\n"
