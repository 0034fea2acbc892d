"""The paper's figures in order, where the run keeps each, and what each caption says.

Each entry names the image files of the run directory that reproduce a figure of the paper,
a paraphrase of what the paper's figure shows and a line on what ours shows, filled in with the
run's numbers (or "not in this run").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from softarm.report.rundir import NOT_IN_RUN, RunData, dig
from softarm.report.table import first_last, fmt, fmt_pair, pct


@dataclass(frozen=True)
class FigureSpec:
    """One figure of the paper and its reproduction.

    Attributes
    ----------
    number : str
        The paper's figure number.
    title : str
        Short title.
    images : tuple of (str, str)
        (path relative to the run directory, label) of each image.
    paper : str
        What the paper's figure shows (paraphrased).
    ours : callable
        ``ours(run)`` says what our figure shows, with the run's numbers.
    """

    number: str
    title: str
    images: tuple[tuple[str, str], ...]
    paper: str
    ours: Callable[[RunData], str]


def _lissajous(run: RunData) -> str:
    m = run.part("lissajous")
    if m is None:
        return f"The Lissajous experiment is {NOT_IN_RUN}."
    cc, rep = dig(m, "cross_coupling"), dig(m, "repeatability_deg")
    return (
        f"The same experiment on the twin at p̄ = {fmt(dig(m, 'pbar_bar'), 'bar')}: the commanded "
        "(Δp_α, Δp_β) path beside the measured (α, β) path. Cross-coupling "
        f"{fmt_pair(pct(dig(cc, 'alpha_from_beta')), pct(dig(cc, 'beta_from_alpha')), '%')}; "
        f"period-to-period repeatability {fmt(dig(rep, 'rms'), '°')} RMS, "
        f"{fmt(dig(rep, 'max'), '°')} max."
    )


def _bode(run: RunData) -> str:
    m = run.part("identify")
    if m is None:
        return f"The identification is {NOT_IN_RUN}."
    f = [dig(m, "axes", a, "resonance_hz") for a in ("alpha", "beta")]
    p = dig(m, "axes", "alpha", "pbar_bar")
    lv = ", ".join(f"{v:g}" for v in p) if isinstance(p, list) else NOT_IN_RUN
    txt = (
        f"Stepped-sine frequency responses of the twin for α and β at p̄ = {lv} bar with the "
        "fitted third-order models."
    )
    if all(isinstance(x, list) and x for x in f):
        txt += (
            f" Resonance of G_α from {f[0][0]:.2f} Hz to {f[0][-1]:.2f} Hz, of G_β from "
            f"{f[1][0]:.2f} Hz to {f[1][-1]:.2f} Hz as p̄ rises."
        )
    return txt


def _params(run: RunData) -> str:
    m = run.part("identify")
    if m is None:
        return f"The identification is {NOT_IN_RUN}."
    r2 = fmt_pair(
        dig(m, "axes", "alpha", "k_linear_r2"), dig(m, "axes", "beta", "k_linear_r2"), "", 3
    )
    return (
        "The fitted η, T, d and k of each p̄ level (with their standard deviations) and the "
        f"polynomials in p̄ of the LPV model, for α and β. R² of a straight line through k: {r2}."
    )


def _tracking(run: RunData) -> str:
    m = run.part("track")
    if m is None:
        return f"The tracking experiment is {NOT_IN_RUN}."

    def rms(case: str) -> str:
        key = f"rms_error_deg_{case}"
        return fmt_pair(dig(m, key, "alpha"), dig(m, key, "beta"))

    pre = dig(m, "reference_prefilter") not in (None, "none")
    what = "feedback and the reference prefilter, no learning" if pre else "feedback only"
    return (
        f"The twin on the {dig(m, 'trajectory') or 'carry'} trajectory, {what}, with the "
        f"load ({fmt(dig(m, 'mass_kg'), 'kg')}) and without. RMS error with load "
        f"{rms('with_load')}, without {rms('no_load')}."
    )


def _learn_line(run: RunData, name: str, label: str) -> str:
    m = run.part(name)
    rms = first_last(m, "rms_error_deg", "alpha")
    mx = first_last(m, "max_error_deg", "alpha")
    if rms is None or mx is None:
        return f"{label}: {NOT_IN_RUN}."
    return (
        f"{label}: α RMS {fmt(rms[0], '°')} → {fmt(rms[1], '°')}, max {fmt(mx[0], '°')} → "
        f"{fmt(mx[1], '°')} after {rms[2]} iterations."
    )


def _ilc(run: RunData) -> str:
    return (
        "For each learning run: iteration 0 against the last iteration, and the error over the "
        "iterations. "
        + _learn_line(run, "learn_return", "Return without load")
        + " "
        + _learn_line(run, "learn_carry", "Carry with load")
    )


def _pick(run: RunData) -> str:
    m = run.part("learn_pick")
    a, b = first_last(m, "max_error_deg", "alpha"), first_last(m, "max_error_deg", "beta")
    if a is None or b is None:
        return f"The learnt axial approach is {NOT_IN_RUN}."
    return (
        "The axial approach on the twin (p̄ raised, the angle references held): max error α "
        f"{fmt(a[0], '°')} → {fmt(a[1], '°')}, β {fmt(b[0], '°')} → {fmt(b[1], '°')} after {a[2]} "
        "iterations; the bottom panel shows the radius."
    )


def _cycle(run: RunData) -> str:
    e = dig(run.metrics, "eject_max_error_deg")
    r = dig(run.metrics, "return_max_error_deg")
    back = (
        ""
        if r is None
        else f"; during the return and its hold {fmt_pair(dig(r, 'alpha'), dig(r, 'beta'))}"
    )
    return (
        "The whole cycle on the twin with the warm start (iteration 0) and after joint learning, "
        "phases marked. Max error during (E), worst over the successful trials: "
        f"{fmt_pair(dig(e, 'alpha'), dig(e, 'beta'))}{back}; cycle time "
        f"{fmt(dig(run.metrics, 'cycle_time_s'), 's')}."
    )


def _sequence(run: RunData) -> str:
    scene = "" if run.scene() is not None else f" (the scene is {NOT_IN_RUN}: arm only)"
    return (
        "Drawn from the twin's truth signals of the final cycle (joint/final_cycle.h5) at the "
        "paper's instants, counted from the start of the saved cycle. Each column shows the arm "
        "from ahead (x up), from the side (x up) and from above: the link from the pivot to the "
        "tip at radius R, the object (orange) at the cup while attached, the tray at the pick "
        f"and the box at the place location (grey, from the run's twin.scene){scene}. Off the "
        "cup the object is drawn schematically (in the tray before the pick, in the box after "
        "the release). The animation plays the whole cycle in real time."
    )


FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec(
        "3",
        "Decoupling by the Delta Representation",
        (("lissajous/figures/lissajous.png", "input path and angle path"),),
        "A Lissajous path in the Delta Representation (p̄ = 1.05 bar, left) and the angle path it "
        "produces (right), run over several periods: the angles reproduce the input shape, "
        "nearly decoupled and highly repeatable; the remaining distortion is put down to "
        "viscoelasticity.",
        _lissajous,
    ),
    FigureSpec(
        "4",
        "Frequency responses and fits",
        (("identify/figures/bode_alpha.png", "G_α"), ("identify/figures/bode_beta.png", "G_β")),
        "Measured frequency responses of G_α at several p̄ with their fits. The resonance moves "
        "to higher frequency as p̄, and so the stiffness, increases; close to resonance the "
        "estimates are less certain (pressure couplings, flexible link modes). G_β is similar.",
        _bode,
    ),
    FigureSpec(
        "5",
        "Model parameters over p̄",
        (("identify/figures/params_alpha.png", "α"), ("identify/figures/params_beta.png", "β")),
        "Stiffness, damping, gain and time constant of the fitted G_α against p̄, with the "
        "polynomials that make the model fully parametric; the stiffness k grows almost "
        "linearly with p̄.",
        _params,
    ),
    FigureSpec(
        "7",
        "Gain-scheduled feedback with and without load",
        (("track/figures/tracking.png", "tracking"),),
        "α (top) and β (bottom) under the gain-scheduled feedback controller with and without "
        "the load: the responses hardly differ, large deflections are reached with no steady-"
        "state error, and large steps far from the origin show some α–β coupling.",
        _tracking,
    ),
    FigureSpec(
        "8",
        "Learning aggressive transitions",
        (
            ("learn_return/figures/iterations.png", "return, no load"),
            ("learn_carry/figures/iterations.png", "carry, with load"),
            ("learn_return/figures/convergence.png", "return: error per iteration"),
            ("learn_carry/figures/convergence.png", "carry: error per iteration"),
        ),
        "Aggressive transitions without the load (top) and with it (bottom), iteration 0 "
        "against the converged ILC. The loaded reference is a little slower and is shaped in β "
        "to clear the object tray.",
        _ilc,
    ),
    FigureSpec(
        "9",
        "Learning the axial approach (pick)",
        (
            ("learn_pick/figures/iterations.png", "pick"),
            ("learn_pick/figures/convergence.png", "pick: error per iteration"),
        ),
        "While p̄ is raised quickly and the radius grows from 347.9 mm to 353.9 mm, learning "
        "keeps α and β on their constant references: the max error falls from 5.5° to 1.4° (α) "
        "and from 4.2° to 0.9° (β) in 25 iterations.",
        _pick,
    ),
    FigureSpec(
        "10",
        "The learnt pick-and-place cycle",
        (
            ("joint/figures/cycle.png", "cycle"),
            ("joint/figures/convergence.png", "joint learning: error per iteration"),
        ),
        "The full cycle with the warm start (iteration 0) and after 33 joint iterations, (E) "
        "marking the ejection impulse. Before joint learning β oscillates when the object "
        "leaves the cup; the non-causal learning removes this, leaving about 0.5° max error in "
        "(E) on both axes. p̄ is constant in phases II and III.",
        _cycle,
    ),
    FigureSpec(
        "11",
        "Image sequence of the cycle",
        (("figures/sequence.png", "sequence"), ("figures/animation.gif", "animation")),
        "Photographs of the real arm during the application: picking the object, moving from "
        "the initial to the terminal pose, and depositing the object.",
        _sequence,
    ),
)
