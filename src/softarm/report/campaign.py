"""The campaign page of ``softarm report DIR`` and the campaign's figures (files only).

A campaign directory (``softarm campaign``) is recognised by its ``campaign.json``. Its figures,
drawn from ``results.csv`` and ``trials.csv``:

* ``figures/success_rate.png``: successful trials per variant, one panel per study, with the
  acceptance line at 29 of 30;
* ``figures/errors.png``: the distribution over trials of the max angle error during the
  ejection (E) per variant, α and β.
"""

from __future__ import annotations

import datetime as _dt
import json
from collections import defaultdict
from html import escape
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

FIGURES = ("success_rate.png", "errors.png")
ACCEPT = 29 / 30


def is_campaign(path: Path) -> bool:
    """Whether ``path`` is a campaign directory."""
    return (Path(path) / "campaign.json").is_file()


def _rows(path: Path) -> list[dict[str, Any]]:
    import csv

    if not path.is_file():
        return []
    with path.open(newline="", encoding="utf-8") as fh:
        return [{k: (v if v != "" else None) for k, v in r.items()} for r in csv.DictReader(fh)]


def by_variant(rows: list[dict[str, Any]]) -> dict[str, dict[str, tuple[int, int]]]:
    """study → variant → (successes, trials), summed over seeds, in table order."""
    out: dict[str, dict[str, tuple[int, int]]] = defaultdict(dict)
    for r in rows:
        s, n = out[r["study"]].get(r["variant"], (0, 0))
        out[r["study"]][r["variant"]] = (s + int(r["successes"]), n + int(r["trials"]))
    return dict(out)


def success_figure(rows: list[dict[str, Any]], title: str) -> Figure:
    """Success rate per variant (horizontal bars, counts annotated), one panel per study."""
    groups = by_variant(rows)
    n_var = max((len(v) for v in groups.values()), default=1)
    fig = Figure(figsize=(9, 1.0 + 0.32 * n_var * max(len(groups), 1)))
    axes = fig.subplots(max(len(groups), 1), 1, squeeze=False)[:, 0]
    for ax, (study, variants) in zip(axes, groups.items(), strict=False):
        names = list(variants)[::-1]
        rate = [variants[v][0] / max(variants[v][1], 1) for v in names]
        colors = ["tab:green" if r >= ACCEPT else "tab:red" for r in rate]
        ax.barh(names, rate, color=colors, alpha=0.8)
        for i, v in enumerate(names):
            s, n = variants[v]
            ax.text(1.01, i, f"{s}/{n}", va="center", fontsize=8)
        ax.axvline(ACCEPT, color="k", ls="--", lw=0.8)
        ax.set_xlim(0, 1.12)
        ax.set_title(f"study {study}", fontsize=10, loc="left")
        ax.tick_params(labelsize=8)
    axes[-1].set_xlabel("successful trials (fraction; dashed: 29 of 30)")
    fig.suptitle(f"Campaign {title}: success rate per variant", fontsize=11)
    fig.tight_layout()
    return fig


def errors_figure(trials: list[dict[str, Any]], title: str) -> Figure:
    """Box plots of the (E) max error per variant [deg] for α and β (trials of every study)."""
    data: dict[str, dict[str, list[float]]] = defaultdict(lambda: {"alpha": [], "beta": []})
    for t in trials:
        label = f"{t['study']}/{t['variant']}"
        for a in ("alpha", "beta"):
            v = t.get(f"eject_max_error_deg_{a}")
            if v is not None:
                data[label][a].append(float(v))
    labels = list(data)
    fig = Figure(figsize=(max(6.0, 1.0 + 0.45 * len(labels)), 7.5))
    axes = fig.subplots(2, 1, sharex=True)
    for ax, a, sym in zip(axes, ("alpha", "beta"), ("α", "β"), strict=True):
        vals = [data[lab][a] or [float("nan")] for lab in labels]
        if labels:
            ax.boxplot(vals, showfliers=True, widths=0.6)
        ax.set_ylabel(f"max |error| in (E), {sym} [deg]")
        ax.grid(alpha=0.3, axis="y")
    axes[-1].set_xticks(range(1, len(labels) + 1), labels, rotation=60, ha="right", fontsize=8)
    fig.suptitle(f"Campaign {title}: ejection-phase error per trial", fontsize=11)
    fig.tight_layout()
    return fig


def make_figures(campaign_dir: Path, title: str = "") -> list[Path]:
    """Draw ``figures/success_rate.png`` and ``figures/errors.png`` from the tables."""
    from softarm.plots import save_figure

    d = Path(campaign_dir)
    rows = [r for r in _rows(d / "results.csv") if r.get("status") == "ok"]
    trials = _rows(d / "trials.csv")
    paths = [d / "figures" / f for f in FIGURES]
    save_figure(success_figure(rows, title), paths[0], dpi=110)
    save_figure(errors_figure(trials, title), paths[1], dpi=110)
    return paths


def _summary_table(summary: dict[str, Any]) -> str:
    head = (
        "<table><thead><tr><th>study</th><th>variant</th><th>cells</th><th>successes</th>"
        "<th>failures by cause</th><th>worst (E) error α, β [°]</th></tr></thead><tbody>"
    )
    out = [head]
    for study, variants in summary.items():
        for v, g in variants.items():
            w = g["eject_max_error_deg_worst"]
            err = ", ".join("—" if w[a] is None else f"{w[a]:.2f}" for a in ("alpha", "beta"))
            fails = ", ".join(f"{k} {n}" for k, n in g["failures"].items()) or "none"
            out.append(
                f"<tr><td>{escape(study)}</td><td>{escape(v)}</td><td>{g['cells']}</td>"
                f"<td>{g['successes']} of {g['trials']}</td><td>{escape(fails)}</td>"
                f"<td>{err}</td></tr>"
            )
    out.append("</tbody></table>")
    return "\n".join(out)


def campaign_page(campaign_dir: Path, embed: bool = True, out: Path | None = None) -> str:
    """The campaign's HTML page: summary per study and variant, variants, figures."""
    import os

    from softarm.report.html import CSS, data_uri

    d = Path(campaign_dir)
    info = json.loads((d / "campaign.json").read_text(encoding="utf-8"))
    imgs = []
    for name in FIGURES:
        p = d / "figures" / name
        if not p.is_file():
            imgs.append(f'<div class="placeholder">{escape(name)}: not in this campaign</div>')
            continue
        base = (out.parent if out is not None else d).resolve()
        src = data_uri(p) if embed else escape(os.path.relpath(p.resolve(), base))
        imgs.append(f'<figure><img src="{src}" alt="{escape(name)}"></figure>')
    variants = "".join(
        f"<li><code>{escape(v)}</code>: {escape(', '.join(f'{k}={x}' for k, x in o.items()))}</li>"
        for v, o in info.get("variants", {}).items()
    )
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>softarm campaign: {escape(info["name"])}
</title><style>{CSS}</style></head><body>
<h1>softarm campaign: {escape(info["name"])}</h1>
<p class="sub">{info["finished"]} of {info["cells"]} cells finished; tables
<code>results.parquet</code>/<code>.csv</code> (one row per cell) and <code>trials.parquet</code>
(one row per trial); each cell's run in <code>cells/</code>.</p>
<h2>Success per variant</h2>
{_summary_table(info.get("summary", {}))}
<h2>Variants</h2><ul>{variants}</ul>
<h2>Figures</h2>
{"".join(imgs)}
<footer>Generated by <code>softarm report</code> on {stamp}.</footer>
</body></html>
"""


def build_campaign_report(campaign_dir: Path, out: Path | None = None, embed: bool = True) -> Path:
    """Write the campaign page (default ``DIR/report.html``), redrawing missing figures."""
    from softarm.results import atomic_write_bytes

    d = Path(campaign_dir)
    if any(not (d / "figures" / f).is_file() for f in FIGURES) and (d / "results.csv").is_file():
        make_figures(d, json.loads((d / "campaign.json").read_text())["name"])
    out = Path(out) if out is not None else d / "report.html"
    atomic_write_bytes(out, campaign_page(d, embed, out).encode("utf-8"))
    return out
