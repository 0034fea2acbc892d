"""The paper's headline figures beside the measured ones (the report's first table).

Paper values come from the packaged ``paper_figures.json``; measured values from the run's
``metrics.json`` files (and, for the radius, the saved final cycle). A value the run does not
have is shown as "not in this run", never estimated.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from softarm.report.rundir import NOT_IN_RUN, RunData, dig, number

QUALITATIVE = "qualitative"


@dataclass(frozen=True)
class Row:
    """One line of the table.

    Attributes
    ----------
    group : str
        Experiment (and paper figure) the line belongs to.
    quantity : str
        What is compared.
    paper : str
        The paper's value (or its qualitative statement).
    measured : str
        This run's value, or :data:`NOT_IN_RUN`.
    where : str
        Where the paper states it.
    """

    group: str
    quantity: str
    paper: str
    measured: str
    where: str = ""

    @property
    def missing(self) -> bool:
        """True if the run does not provide the measured value."""
        return self.measured == NOT_IN_RUN


def fmt(value: Any, unit: str = "", digits: int = 2) -> str:
    """A number with ``digits`` decimals and its unit; :data:`NOT_IN_RUN` for no number."""
    v = number(value)
    if v is None:
        return NOT_IN_RUN
    sep = "" if unit in ("°", "%", "") else " "
    return f"{v:.{digits}f}{sep}{unit}"


def pfmt(value: Any, unit: str = "") -> str:
    """A paper value as the paper prints it (no added decimals)."""
    v = number(value)
    if v is None:
        return "not stated"
    sep = "" if unit in ("°", "%", "") else " "
    return f"{v:g}{sep}{unit}"


def fmt_pair(a: Any, b: Any, unit: str = "°", digits: int = 2, names: str = "α, β") -> str:
    """Two values (α and β by default), or :data:`NOT_IN_RUN` if either is missing."""
    if number(a) is None or number(b) is None:
        return NOT_IN_RUN
    na, nb = names.split(", ")
    return f"{na} {fmt(a, unit, digits)}, {nb} {fmt(b, unit, digits)}"


def _series(m: dict[str, Any] | None, key: str, axis: str) -> list[float] | None:
    vals = dig(m, key, axis)
    if not isinstance(vals, list) or not vals or any(number(v) is None for v in vals):
        return None
    return [float(v) for v in vals]


def first_last(m: dict[str, Any] | None, key: str, axis: str) -> tuple[float, float, int] | None:
    """Iteration 0, the last iteration and its index of a per-iteration error series."""
    vals = _series(m, key, axis)
    return None if vals is None else (vals[0], vals[-1], len(vals) - 1)


def _arrow(fl: tuple[float, float, int] | None, unit: str = "°") -> str:
    if fl is None:
        return NOT_IN_RUN
    return f"{fmt(fl[0], unit)} → {fmt(fl[1], unit)} (it. {fl[2]})"


def _final(fl: tuple[float, float, int] | None) -> str:
    return NOT_IN_RUN if fl is None else f"{fmt(fl[1], '°')} (it. {fl[2]})"


def pct(v: Any) -> float | None:
    x = number(v)
    return None if x is None else 100.0 * x


def _lissajous_rows(run: RunData, paper: dict[str, Any]) -> list[Row]:
    m = run.part("lissajous")
    g = "Decoupling (Fig. 3)"
    cc = dig(m, "cross_coupling")
    rep = dig(m, "repeatability_deg")
    return [
        Row(
            g,
            "p̄ during the Lissajous run",
            pfmt(dig(paper, "lissajous", "pbar_bar", "value"), "bar"),
            fmt(dig(m, "pbar_bar"), "bar"),
            "Fig. 3 caption",
        ),
        Row(
            g,
            "Cross-coupling (α from Δp_β, β from Δp_α)",
            f"small ({QUALITATIVE})",
            fmt_pair(pct(dig(cc, "alpha_from_beta")), pct(dig(cc, "beta_from_alpha")), "%", 2),
            "Sec. III",
        ),
        Row(
            g,
            "Repeatability over periods (RMS, max)",
            f"high ({QUALITATIVE})",
            fmt_pair(dig(rep, "rms"), dig(rep, "max"), "°", 2, "RMS, max"),
            "Fig. 3 caption",
        ),
    ]


def _resonance(m: dict[str, Any] | None) -> str:
    parts = []
    for axis in ("alpha", "beta"):
        f = dig(m, "axes", axis, "resonance_hz")
        if not isinstance(f, list) or not f or any(number(v) is None for v in f):
            return NOT_IN_RUN
        rising = dig(m, "axes", axis, "resonance_increasing")
        word = {True: "rising", False: "not monotone"}.get(rising, "")
        sym = "α" if axis == "alpha" else "β"
        parts.append(f"{sym} {f[0]:.2f} → {f[-1]:.2f} Hz {word}".rstrip())
    return "; ".join(parts)


def _identify_rows(run: RunData, paper: dict[str, Any]) -> list[Row]:
    m = run.part("identify")
    g = "Identification (Figs. 4–5)"
    levels = dig(m, "axes", "alpha", "pbar_bar")
    holdout = dig(m, "holdout_frf_max_rel_error_fitted_band")
    if holdout is None:
        holdout = dig(m, "holdout", "max_rel_error_fitted_band")
    median = [dig(m, "holdout", "axes", a, "median_rel_error") for a in ("alpha", "beta")]
    return [
        Row(
            g,
            "Number of p̄ levels identified",
            pfmt(dig(paper, "identification", "pbar_values", "value")),
            fmt(len(levels), "", 0) if isinstance(levels, list) else NOT_IN_RUN,
            "Sec. IV-B",
        ),
        Row(
            g,
            "Resonance frequency as p̄ rises (lowest → highest p̄)",
            f"shifts to higher frequency ({QUALITATIVE})",
            _resonance(m),
            "Fig. 4 caption",
        ),
        Row(
            g,
            "Linearity of the stiffness k(p̄) (R² of a line)",
            f"strong linear relation ({QUALITATIVE})",
            fmt_pair(
                dig(m, "axes", "alpha", "k_linear_r2"), dig(m, "axes", "beta", "k_linear_r2"), "", 3
            ),
            "Fig. 5 caption",
        ),
        Row(
            g,
            "Hold-out FRF relative error (max in the fitted band)",
            "not reported",
            fmt(holdout, "", 3),
            "",
        ),
        Row(
            g,
            "Hold-out FRF relative error (median)",
            "not reported",
            fmt_pair(median[0], median[1], "", 3),
            "",
        ),
    ]


def _tracking_rows(run: RunData, paper: dict[str, Any]) -> list[Row]:
    m = run.part("track")
    carry = run.part("learn_carry")
    p = dig(paper, "tracking_ilc_with_load")
    rms0 = dig(m, "rms_error_deg_with_load", "alpha")
    max0 = dig(m, "max_error_deg_with_load", "alpha")
    if rms0 is None:  # the learning run's iteration 0 is the same experiment
        rms0 = dig(carry, "rms_error_deg", "alpha", 0)
        max0 = dig(carry, "max_error_deg", "alpha", 0)
    rms = first_last(carry, "rms_error_deg", "alpha")
    mx = first_last(carry, "max_error_deg", "alpha")
    it = dig(p, "rms_error_alpha_deg", "final_iteration")
    g7, g8 = "Tracking with load, iteration 0 (Figs. 7–8)", "Learning: carry with load (Fig. 8)"
    ret = run.part("learn_return")
    return [
        Row(
            g7,
            "α RMS error, no learning",
            pfmt(dig(p, "rms_error_alpha_deg", "iteration_0"), "°"),
            fmt(rms0, "°"),
            "Sec. V-B",
        ),
        Row(
            g7,
            "α max error, no learning",
            pfmt(dig(p, "max_error_alpha_deg", "iteration_0"), "°"),
            fmt(max0, "°"),
            "Sec. V-B",
        ),
        Row(
            g8,
            "α RMS error after learning",
            f"{pfmt(dig(p, 'rms_error_alpha_deg', 'final'), '°')} (it. {it})",
            _final(rms),
            "Sec. V-B",
        ),
        Row(
            g8,
            "α max error after learning",
            f"{pfmt(dig(p, 'max_error_alpha_deg', 'final'), '°')} (it. {it})",
            _final(mx),
            "Sec. V-B",
        ),
        Row(
            "Learning: return without load (Fig. 8)",
            "α max error, it. 0 → last",
            f"converges ({QUALITATIVE})",
            _arrow(first_last(ret, "max_error_deg", "alpha")),
            "Fig. 8 caption",
        ),
    ]


def _pick_rows(run: RunData, paper: dict[str, Any]) -> list[Row]:
    m = run.part("learn_pick")
    g = "Learning: pick, axial approach (Fig. 9)"
    rows = []
    for axis, sym in (("alpha", "α"), ("beta", "β")):
        p = dig(paper, "picking_ilc", f"max_error_{axis}_deg")
        pv = f"{pfmt(dig(p, 'iteration_0'), '°')} → {pfmt(dig(p, 'final'), '°')} "
        pv += f"(it. {dig(p, 'final_iteration')})"
        rows.append(
            Row(
                g,
                f"{sym} max error, it. 0 → last",
                pv,
                _arrow(first_last(m, "max_error_deg", axis)),
                "Fig. 9 caption",
            )
        )
    arm = dig(paper, "arm")
    r0, r1 = dig(arm, "radius_R0_mm", "value"), dig(arm, "radius_extended_mm", "value")
    rows.append(
        Row(
            g,
            "Radius R before → after the axial approach",
            f"{pfmt(r0, 'mm')} → {pfmt(r1, 'mm')}",
            run_radius(run),
            "Fig. 9 caption",
        )
    )
    return rows


def run_radius(run: RunData) -> str:
    """Smallest → largest radius of the arm in the saved final cycle (truth channel)."""
    r = run.final_cycle_radius_m()
    if r is None:
        return NOT_IN_RUN
    return f"{fmt(r[0] * 1e3, 'mm', 1)} → {fmt(r[1] * 1e3, 'mm', 1)} (final cycle)"


def _joint_iterations(run: RunData) -> Any:
    learning = dig(run.metrics, "learning")
    for src in (learning, run.part("joint")):
        n = dig(src, "iterations")
        if number(n) is not None:
            return n
        series = _series(src, "rms_error_deg", "alpha")
        if series is not None:
            return len(series) - 1
    return None


def _trials(run: RunData) -> tuple[Any, Any]:
    m = run.metrics
    if number(dig(m, "trials")) is not None:
        return dig(m, "successes"), dig(m, "trials")
    if run.trials:
        return sum(bool(t.get("success")) for t in run.trials), len(run.trials)
    return None, None


def _failures(run: RunData) -> str:
    f = dig(run.metrics, "failures")
    if not isinstance(f, dict):
        if not run.trials:
            return NOT_IN_RUN
        f = {}
        for t in run.trials:
            if not t.get("success"):
                f[str(t.get("cause", "unknown"))] = f.get(str(t.get("cause", "unknown")), 0) + 1
    bad = {k: v for k, v in f.items() if number(v)}
    return ", ".join(f"{k}: {int(v)}" for k, v in sorted(bad.items())) or "none"


def _pnp_rows(run: RunData, paper: dict[str, Any]) -> list[Row]:
    m = run.metrics
    p = dig(paper, "pick_and_place")
    g = "Pick-and-place (Figs. 10–11)"
    ok, n = _trials(run)
    pe = dig(p, "eject_phase_max_error_deg")
    paper_ok = (
        f"{dig(p, 'consecutive_successes', 'value')} of {dig(p, 'consecutive_successes', 'of')}"
    )
    return [
        Row(
            g,
            "Cycle time",
            pfmt(dig(p, "cycle_s", "value"), "s"),
            fmt(dig(m, "cycle_time_s"), "s"),
            "Sec. VI-B",
        ),
        Row(
            g,
            "Joint learning iterations after the warm start",
            pfmt(dig(p, "joint_learning_iterations_after_warm_start", "value")),
            fmt(_joint_iterations(run), "", 0),
            "Fig. 10 caption",
        ),
        Row(
            g,
            "Max error during the ejection phase (E), worst successful trial",
            f"≈ α {pfmt(dig(pe, 'alpha'), '°')}, β {pfmt(dig(pe, 'beta'), '°')}",
            fmt_pair(dig(m, "eject_max_error_deg", "alpha"), dig(m, "eject_max_error_deg", "beta")),
            "Fig. 10 caption",
        ),
        Row(
            g,
            "Successful consecutive trials",
            paper_ok,
            NOT_IN_RUN if number(n) is None or number(ok) is None else f"{int(ok)} of {int(n)}",
            "Sec. VI-B",
        ),
        Row(g, "Failures by cause", "none in the 50 shown", _failures(run), "Sec. VI-B"),
    ]


def _ours_rows(run: RunData) -> list[Row]:
    m = run.metrics
    rate = number(dig(m, "iteration0_success_rate"))
    g = "Beyond the paper"
    return [
        Row(
            g,
            "Success rate without learning (iteration 0)",
            f"deposition goes out of control ({QUALITATIVE})",
            NOT_IN_RUN if rate is None else f"{100 * rate:.0f}%",
            "Sec. VI-B",
        ),
        Row(
            g,
            "Wall time of the whole pipeline",
            "not reported",
            fmt(dig(m, "pipeline_seconds"), "s", 0),
            "",
        ),
    ]


def headline_rows(run: RunData, paper: dict[str, Any]) -> Sequence[Row]:
    """Every headline figure of the paper beside the run's value, in the paper's order.

    Parameters
    ----------
    run : RunData
        The loaded run directory (parts may be missing).
    paper : dict
        The paper's figures (:func:`softarm.report.rundir.load_paper_figures`).

    Returns
    -------
    sequence of Row
    """
    return [
        *_lissajous_rows(run, paper),
        *_identify_rows(run, paper),
        *_tracking_rows(run, paper),
        *_pick_rows(run, paper),
        *_pnp_rows(run, paper),
        *_ours_rows(run),
    ]
