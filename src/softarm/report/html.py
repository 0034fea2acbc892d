"""One self-contained HTML page for a run: the paper-vs-measured table, then the figures.

Images are embedded as base64 data URIs so the page can be mailed on its own. A small inline
script marks ``<body>`` with ``data-images-ok`` once the page has loaded (used by the headless
browser test).
"""

from __future__ import annotations

import base64
import datetime as _dt
from collections.abc import Sequence
from html import escape
from pathlib import Path
from typing import Any

from softarm.report.figures import FIGURES, FigureSpec
from softarm.report.rundir import NOT_IN_RUN, RunData, dig, number
from softarm.report.table import Row, fmt

MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".svg": "image/svg+xml"}

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;max-width:1100px;
margin:2em auto;padding:0 1em;color:#1a1a1a;line-height:1.45;background:#fff}
h1{margin-bottom:.2em}h2{margin-top:2em;border-bottom:1px solid #ddd;padding-bottom:.2em}
.sub{color:#555;margin-top:0}
table{border-collapse:collapse;width:100%;font-size:.92em}
th,td{border:1px solid #ddd;padding:.35em .6em;text-align:left;vertical-align:top}
th{background:#f3f5f8}tr.group td{background:#eef3fa;font-weight:600}
td.missing,span.missing{color:#a33;font-style:italic}
figure{margin:1.5em 0;padding:1em;border:1px solid #e3e3e3;border-radius:6px}
figure img{max-width:100%;height:auto;display:block;margin:.5em auto}
.imgs{display:flex;flex-wrap:wrap;gap:.5em;justify-content:center}
.imgs div{flex:1 1 45%;min-width:300px;text-align:center;font-size:.85em;color:#555}
.imgs div.wide{flex-basis:100%}
figcaption{font-size:.92em}figcaption p{margin:.3em 0}
.placeholder{border:2px dashed #d99;color:#a33;padding:1.5em;text-align:center;font-style:italic}
footer{margin-top:3em;color:#777;font-size:.85em}
"""

CHECK_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  document.body.setAttribute('data-images-total', String(imgs.length));
  document.body.setAttribute('data-images-failed', String(bad.length));
  document.body.setAttribute('data-images-ok', bad.length === 0 ? 'true' : 'false');
});
"""

WIDE = ("cycle.png", "sequence.png", "tracking.png", "lissajous.png")


def data_uri(path: Path) -> str:
    """The file at ``path`` as a base64 ``data:`` URI."""
    mime = MIME.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def _cell(text: str) -> str:
    cls = ' class="missing"' if text == NOT_IN_RUN else ""
    return f"<td{cls}>{escape(text)}</td>"


def table_html(rows: Sequence[Row]) -> str:
    """The paper-vs-measured table, grouped by experiment."""
    out = [
        '<table id="headline"><thead><tr><th>Quantity</th><th>Paper</th><th>This run</th>'
        "<th>Where in the paper</th></tr></thead><tbody>"
    ]
    group = None
    for r in rows:
        if r.group != group:
            group = r.group
            out.append(f'<tr class="group"><td colspan="4">{escape(group)}</td></tr>')
        out.append(
            f"<tr>{_cell(r.quantity)}{_cell(r.paper)}{_cell(r.measured)}{_cell(r.where)}</tr>"
        )
    out.append("</tbody></table>")
    return "\n".join(out)


def figure_html(
    spec: FigureSpec, run: RunData, embed: bool = True, base: Path | None = None
) -> str:
    """One ``<figure>``: its images (or "not in this run" placeholders) and the caption.

    Parameters
    ----------
    spec : FigureSpec
        The figure.
    run : RunData
        The run directory.
    embed : bool
        Embed images as data URIs (else link them relative to ``base``).
    base : Path, optional
        Directory of the HTML file (for relative links).
    """
    cells = []
    for rel, label in spec.images:
        path = run.figure(rel)
        wide = ' class="wide"' if Path(rel).name in WIDE else ""
        if path is None:
            cells.append(
                f'<div{wide}><div class="placeholder">{escape(label)}: {escape(rel)} — '
                f"{NOT_IN_RUN}</div></div>"
            )
            continue
        if embed:
            src = data_uri(path)
        else:
            src = escape(Path(_relpath(path, base or run.root)).as_posix())
        alt = f"Fig. {spec.number} ({label}), reproduced from {rel}"
        cells.append(f'<div{wide}><img src="{src}" alt="{escape(alt)}"><br>{escape(label)}</div>')
    return (
        f'<figure id="fig{spec.number}"><div class="imgs">{"".join(cells)}</div>'
        f"<figcaption><p><b>Fig. {spec.number}. {escape(spec.title)}.</b></p>"
        f"<p><b>Paper:</b> {escape(spec.paper)}</p>"
        f"<p><b>This run:</b> {escape(spec.ours(run))}</p></figcaption></figure>"
    )


def _relpath(path: Path, base: Path) -> str:
    import os

    return os.path.relpath(path.resolve(), base.resolve())


def trials_html(run: RunData) -> str:
    """Summary of ``trials/manifest.jsonl``: successes, failures by cause, first failures."""
    if not run.trials:
        return f'<p class="missing"><span class="missing">Trials: {NOT_IN_RUN}.</span></p>'
    n = len(run.trials)
    ok = sum(bool(t.get("success")) for t in run.trials)
    causes: dict[str, list[Any]] = {}
    for t in run.trials:
        if not t.get("success"):
            causes.setdefault(str(t.get("cause") or "unknown"), []).append(
                t.get("trial", t.get("index"))
            )
    streak = best = 0
    for t in run.trials:
        streak = streak + 1 if t.get("success") else 0
        best = max(best, streak)
    lines = [
        f"<li>{ok} of {n} trials succeeded; longest run of consecutive successes: {best}.</li>"
    ]
    for cause, idx in sorted(causes.items()):
        shown = ", ".join(str(i) for i in idx[:10]) + (" …" if len(idx) > 10 else "")
        lines.append(f"<li>{escape(cause)}: {len(idx)} (trials {escape(shown)})</li>")
    return "<ul>" + "".join(lines) + "</ul>"


def pressure_html(run: RunData) -> str:
    """The commanded setpoints against the pressure limit (``metrics.json`` → ``pressure``):
    per part of the run, the highest setpoint, the samples the clip to the limit cut and the
    highest measured bellows pressure."""
    rec = run.metrics.get("pressure") if isinstance(run.metrics, dict) else None
    if not isinstance(rec, dict):
        return ""
    items = []
    for key, label, unit in (("joint_iterations", "joint learning", "iterations"),
                             ("trials", "trials", "trials"),
                             ("iteration0", "iteration-0 trials", "trials")):  # fmt: skip
        p = rec.get(key)
        if not isinstance(p, dict) or p.get("setpoint_max_bar") is None:
            continue
        cut = p.get("clamped_samples")
        how = (
            "the clip never cut a setpoint"
            if cut == 0
            else f"the clip cut {cut} samples in {p.get('clamped_records')} {unit}"
            if cut is not None
            else "clip not logged"
        )
        meas = p.get("measured_max_bar")
        seen = "" if meas is None else f"; highest measured {fmt(meas, 'bar')}"
        items.append(
            f"<li>{label}: highest setpoint {fmt(p['setpoint_max_bar'], 'bar')}; {how}{seen}</li>"
        )
    if not items:
        return ""
    lim = escape(fmt(rec.get("limit_bar"), "bar"))
    return (
        f"<p>Commanded bellows setpoints against the limit of {lim} "
        "(<code>safety.max_pressure_bar</code>), and the highest bellows pressure measured at "
        "the outer rate:</p><ul>" + "".join(items) + "</ul>"
    )


def return_path_html(run: RunData) -> str:
    """The return's p̄ raise chosen on the arm (stage ``return_path``), when the run has one:
    each candidate's median score and per-repeat scores, or why it was skipped."""
    rec = run.metrics.get("return_path") if isinstance(run.metrics, dict) else None
    if not isinstance(rec, dict) or "candidates" not in rec:
        return ""
    w = rec.get("weights_deg") or ["?", "?"]
    rows = []
    for c in rec["candidates"]:
        bar = escape(f"{c.get('return_bar')}")
        if "skipped" in c:
            why = escape(str(c["skipped"]))
            rows.append(f'<tr><td>{bar}</td><td colspan="3">skipped: {why}</td></tr>')
            continue
        reps = escape(", ".join(f"{v:.2f}" for v in c.get("repeat_scores", [])))
        pv = fmt(c["p_vs_lowest"]) if "p_vs_lowest" in c else "–"
        rows.append(
            f"<tr><td>{bar}</td><td>{fmt(c.get('score'))}</td><td>{reps}</td><td>{pv}</td></tr>"
        )
    lowest = rec.get("lowest_score_bar", rec.get("chosen_return_bar"))
    tie = ""
    if "significance" in rec:
        tie = (
            f" The lowest median was {escape(str(lowest))} bar's; a larger raise whose repeats "
            "are not significantly worse (one-sided Mann–Whitney U, p ≥ "
            f"{escape(str(rec['significance']))}) is preferred."
        )
    return (
        "<h2>The return's stiffness, chosen on the arm</h2>"
        f"<p>Stage <code>return_path</code> learnt the return alone with each candidate raise of "
        f"p̄ and kept <b>{escape(str(rec.get('chosen_return_bar')))} bar</b>. The score is the "
        f"median over the repeats of max(e<sub>α</sub>/{escape(str(w[0]))}°, "
        f"e<sub>β</sub>/{escape(str(w[1]))}°), e the repeat's max error.{tie}</p>"
        '<table id="return-path"><thead><tr><th>raise [bar]</th><th>median score</th>'
        "<th>per repeat</th><th>p against the lowest</th></tr></thead><tbody>"
        + "".join(rows)
        + "</tbody></table>"
    )


def _intro(run: RunData) -> str:
    prov = run.provenance or {}
    bits = []
    for key, label in (("seed", "seed"), ("git_revision", "code"), ("created", "created")):
        v = prov.get(key)
        if v is not None:
            bits.append(f"{label} {escape(str(v))}")
    m = run.metrics
    ok, n = dig(m, "successes"), dig(m, "trials")
    summary = (
        f"{int(ok)} of {int(n)} pick-and-place trials succeeded, cycle time "
        f"{fmt(dig(m, 'cycle_time_s'), 's')}."
        if number(ok) is not None and number(n) is not None
        else f"Pick-and-place trials: {NOT_IN_RUN}."
    )
    return (
        "<p>This page compares a softarm run with Zughaibi, Hofer and D'Andrea, “A Fast and "
        "Reliable Pick-and-Place Application with a Spherical Soft Robotic Arm”. The arm is the "
        "simulated twin unless the run says otherwise. Every number and image below was read "
        "from the run directory's saved results; nothing was re-simulated. Parts the run does "
        f"not contain are marked “{NOT_IN_RUN}”.</p>"
        f"<p><b>{escape(summary)}</b></p>"
        f'<p class="sub">Run directory: <code>{escape(run.root.name)}</code>'
        + (f" · {'; '.join(bits)}" if bits else "")
        + "</p>"
    )


def render_page(
    run: RunData, rows: Sequence[Row], embed: bool = True, out: Path | None = None
) -> str:
    """The whole HTML page.

    Parameters
    ----------
    run : RunData
        The run directory.
    rows : sequence of Row
        The paper-vs-measured table (:func:`softarm.report.table.headline_rows`).
    embed : bool
        Embed images (self-contained page) rather than link them.
    out : Path, optional
        Where the page will be written (for relative links when not embedding).

    Returns
    -------
    str
    """
    base = out.parent if out is not None else run.root
    figs = "\n".join(figure_html(s, run, embed, base) for s in FIGURES)
    from softarm.report.mass import FIGURE, mass_html

    mass_png = run.figure(FIGURE)
    if mass_png is None:
        mass_src = None
    else:
        mass_src = data_uri(mass_png) if embed else escape(_relpath(mass_png, base))
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>softarm report: {escape(run.root.name)}</title>
<style>{CSS}</style></head>
<body data-images-ok="pending">
<h1>softarm: pick-and-place with a spherical soft robotic arm</h1>
<p class="sub">Reproduction report of the paper's experiments</p>
{_intro(run)}
<h2>Paper vs. this run</h2>
{table_html(rows)}
<h2>Figures, in the paper's order</h2>
{figs}
<h2>Consecutive trials</h2>
{trials_html(run)}
{pressure_html(run)}
{return_path_html(run)}
{mass_html(run, mass_src)}
<footer>Generated by <code>softarm report</code> on {stamp}. Paper values: packaged
<code>softarm/data/paper_figures.json</code>.</footer>
<script>{CHECK_SCRIPT}</script>
</body></html>
"""
