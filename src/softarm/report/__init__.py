"""``softarm report``: one HTML page reproducing the paper's figures and headline numbers from
a run directory's saved results (never re-simulating).

The report package reads files only; it never imports the twin or the simulated backend.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from softarm.report.rundir import NOT_IN_RUN, RunData, dig, load_paper_figures, load_run
from softarm.report.table import Row, headline_rows

__all__ = ["NOT_IN_RUN", "ReportResult", "Row", "build_report", "headline_rows", "load_run"]

DEFAULT_TIMES_S = (0.0, 1.02, 1.57, 1.89)


@dataclass
class ReportResult:
    """What :func:`build_report` wrote.

    Attributes
    ----------
    html : Path
        The page.
    figures : list of Path
        Figures made by the report (Fig. 11 sequence and animation).
    missing : list of str
        Table rows and figure files that are not in the run.
    """

    html: Path
    figures: list[Path] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)


def make_sequence_figures(run: RunData, times_s: tuple[float, ...]) -> list[Path]:
    """Fig. 11 from ``joint/final_cycle.h5``: ``figures/sequence.png`` and ``animation.gif``.

    Returns the files written (none if the final cycle is not in the run).
    """
    from softarm.plots import save_figure
    from softarm.report.animation import SceneGeometry, save_animation, sequence_figure

    log = run.final_cycle()
    if log is None or log.time_s.size == 0 or "radius_m" not in log.truth:
        return []
    scene = SceneGeometry.from_config(run.config)
    out = run.root / "figures"
    out.mkdir(parents=True, exist_ok=True)
    save_figure(sequence_figure(log, scene, times_s), out / "sequence.png", dpi=110)
    save_animation(log, scene, out / "animation.gif")
    return [out / "sequence.png", out / "animation.gif"]


def build_report(run_dir: Path, out: Path | None = None, embed: bool = True) -> ReportResult:
    """Write the report page of ``run_dir`` (default ``run_dir/report.html``).

    Parameters
    ----------
    run_dir : Path
        A run directory (any part may be missing), or a campaign directory
        (:mod:`softarm.report.campaign`).
    out : Path, optional
        The HTML file to write.
    embed : bool
        Embed the images (self-contained page); otherwise link them relatively.

    Returns
    -------
    ReportResult
    """
    from softarm.report.figures import FIGURES
    from softarm.report.html import render_page
    from softarm.results import atomic_write_bytes

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run directory {run_dir} does not exist")
    from softarm.report.campaign import build_campaign_report, is_campaign

    if is_campaign(run_dir):  # a campaign directory (softarm campaign): its own page
        return ReportResult(html=build_campaign_report(run_dir, out, embed))
    out = Path(out) if out is not None else run_dir / "report.html"
    paper = load_paper_figures()
    times = dig(paper, "pick_and_place", "image_sequence_times_s", "value")
    times_s = tuple(float(t) for t in times) if isinstance(times, list) else DEFAULT_TIMES_S
    run = load_run(run_dir)
    made = make_sequence_figures(run, times_s)
    from softarm.report.mass import make_mass_figure

    mass_png = make_mass_figure(run)
    made += [mass_png] if mass_png is not None else []
    rows = headline_rows(run, paper)
    page = render_page(run, rows, embed=embed, out=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, page.encode("utf-8"))
    missing = [f"{r.group}: {r.quantity}" for r in rows if r.missing]
    missing += [rel for s in FIGURES for rel, _ in s.images if run.figure(rel) is None]
    return ReportResult(html=out, figures=made, missing=missing)
