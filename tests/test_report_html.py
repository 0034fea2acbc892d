"""Report: the paper-vs-measured table, an incomplete run, the CLI and the page in Chromium."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from softarm.cli import app
from softarm.report import NOT_IN_RUN, ReportResult, build_report, headline_rows, load_run
from softarm.report.rundir import load_paper_figures
from tests.test_report_rundir import make_run

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


@pytest.fixture(scope="module")
def complete_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ReportResult]:
    """A complete synthetic run and its report (built once: the GIF takes a few seconds)."""
    root = make_run(tmp_path_factory.mktemp("report") / "run")
    return root, build_report(root)


def _rows(tmp_path: Path, complete: bool = True) -> dict[str, tuple[str, str]]:
    run = load_run(make_run(tmp_path / "run", complete=complete))
    rows = headline_rows(run, load_paper_figures())
    return {f"{r.group} | {r.quantity}": (r.paper, r.measured) for r in rows}


def _find(rows: dict[str, tuple[str, str]], *words: str) -> tuple[str, str]:
    hits = [v for k, v in rows.items() if all(w in k for w in words)]
    assert len(hits) == 1, (words, list(rows))
    return hits[0]


def test_table_puts_each_paper_figure_beside_the_measured_one(tmp_path: Path) -> None:
    rows = _rows(tmp_path)
    assert _find(rows, "Cycle time") == ("2.78 s", "2.78 s")
    assert _find(rows, "Joint learning iterations") == ("33", "12")
    assert _find(rows, "ejection phase") == ("≈ α 0.5°, β 0.5°", "α 0.41°, β 0.62°")
    assert _find(rows, "Successful consecutive") == ("50 of 50", "19 of 20")
    assert _find(rows, "Failures by cause")[1] == "missed_box: 1"
    assert _find(rows, "iteration 0 (Figs", "α RMS") == ("3.3°", "7.70°")
    assert _find(rows, "iteration 0 (Figs", "α max") == ("18.9°", "23.00°")
    carry_rms = _find(rows, "carry", "α RMS")
    assert carry_rms[0] == "0.32° (it. 24)" and carry_rms[1].endswith("(it. 10)")
    assert float(carry_rms[1].split("°")[0]) == pytest.approx(7.7 * np.exp(-3.0), abs=0.006)
    pick_a, pick_b = _find(rows, "pick", "α max"), _find(rows, "pick", "β max")
    assert pick_a[0] == "5.5° → 1.4° (it. 25)" and pick_b[0] == "4.2° → 0.9° (it. 25)"
    assert pick_a[1].startswith("1.80° → ") and pick_a[1].endswith("(it. 10)")
    assert _find(rows, "Radius R") == ("347.9 mm → 353.9 mm", "347.9 mm → 353.9 mm (final cycle)")
    assert _find(rows, "Cross-coupling")[1] == "α 0.60%, β 0.70%"
    assert _find(rows, "Repeatability")[1] == "RMS 0.08°, max 0.22°"
    assert _find(rows, "k(p̄)")[1] == "α 0.980, β 0.980"
    assert _find(rows, "Hold-out", "max")[1] == "0.204"
    assert "rising" in _find(rows, "Resonance")[1]
    assert _find(rows, "without learning (iteration 0)")[1] == "0%"
    assert _find(rows, "Wall time")[1] == "251 s"
    assert all(m != NOT_IN_RUN for _, m in rows.values())  # the complete run has every value


def test_table_of_an_incomplete_run_says_not_in_this_run(tmp_path: Path) -> None:
    rows = _rows(tmp_path, complete=False)
    for words in (
        ("Cycle time",),
        ("ejection",),
        ("Successful",),
        ("pick", "α max"),
        ("Radius R",),
        ("Wall time",),
    ):
        assert _find(rows, *words)[1] == NOT_IN_RUN, words
    assert _find(rows, "Cycle time")[0] == "2.78 s"  # the paper's side is still shown
    assert _find(rows, "Cross-coupling")[1] != NOT_IN_RUN  # present parts keep their values


def test_report_of_an_incomplete_run(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", complete=False)
    res = build_report(root)
    page = res.html.read_text(encoding="utf-8")
    assert res.html == root / "report.html" and res.figures == []
    assert not (root / "figures" / "sequence.png").exists()
    for rel in (
        "joint/figures/cycle.png",
        "figures/sequence.png",
        "figures/animation.gif",
        "identify/figures/bode_alpha.png",
        "learn_pick/figures/iterations.png",
    ):
        assert f"{rel} — {NOT_IN_RUN}" in page, rel
        assert rel in res.missing
    assert f"Trials: {NOT_IN_RUN}" in page
    assert page.count(NOT_IN_RUN) >= 15
    assert "lissajous/figures/lissajous.png" not in res.missing


def test_report_of_an_empty_directory_does_not_crash(tmp_path: Path) -> None:
    res = build_report(tmp_path)
    page = res.html.read_text(encoding="utf-8")
    assert "Fig. 11" in page and "<img" not in page
    assert page.count(NOT_IN_RUN) > 30


def test_report_of_a_complete_run_embeds_every_figure(
    complete_report: tuple[Path, ReportResult],
) -> None:
    root, res = complete_report
    page = res.html.read_text(encoding="utf-8")
    assert res.html == root / "report.html" and res.missing == []
    assert res.figures == [root / "figures" / "sequence.png", root / "figures" / "animation.gif"]
    gif = Image.open(root / "figures" / "animation.gif")
    assert gif.n_frames == 35  # 2.78 s at 12.5 frames per second
    seq = Image.open(root / "figures" / "sequence.png")
    assert seq.width > seq.height  # four instants side by side
    srcs = re.findall(r'<img src="([^"]+)"', page)
    assert len(srcs) == 16 and all(s.startswith("data:image/") for s in srcs)
    order = [page.index(f'id="fig{n}"') for n in ("3", "4", "5", "7", "8", "9", "10", "11")]
    assert page.index('id="headline"') < order[0] and order == sorted(order)
    assert str(root.parent) not in page  # no absolute path of this machine in the page
    assert "t = 1.57 s" not in page  # the times are in the image, the caption names the source
    assert "joint/final_cycle.h5" in page


def test_report_cli(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", complete=False)
    result = CliRunner().invoke(app, ["report", str(root), "--out", str(tmp_path / "r.html")])
    assert result.exit_code == 0, result.output
    assert "not in this run" in result.output and (tmp_path / "r.html").is_file()
    bad = CliRunner().invoke(app, ["report", str(tmp_path / "nope")])
    assert bad.exit_code == 2


def _chromium() -> str | None:
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _chromium_cmd(binary: str, profile: Path) -> list[str]:
    return [
        binary,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        f"--user-data-dir={profile}",
    ]


def test_report_renders_in_headless_chromium(
    tmp_path: Path, complete_report: tuple[Path, ReportResult]
) -> None:
    binary = _chromium()
    if binary is None:
        pytest.skip("no chromium binary on this machine (apt-get install -y chromium)")
    url = complete_report[1].html.resolve().as_uri()
    shot = tmp_path / "shot.png"
    subprocess.run(
        [
            *_chromium_cmd(binary, tmp_path / "p1"),
            f"--screenshot={shot}",
            "--window-size=1200,3000",
            url,
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    img = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert img.shape == (3000, 1200)
    assert img.std() > 10 and (img < 128).mean() > 0.01  # text and figures, not a blank page
    dom = subprocess.run(
        [*_chromium_cmd(binary, tmp_path / "p2"), "--virtual-time-budget=10000", "--dump-dom", url],
        check=True,
        capture_output=True,
        timeout=120,
        text=True,
    ).stdout
    body = re.search(r"<body[^>]*>", dom)
    assert body is not None, dom[:500]
    assert 'data-images-total="16"' in body.group(0), body.group(0)
    assert 'data-images-failed="0"' in body.group(0) and 'data-images-ok="true"' in body.group(0)


def test_linked_images_are_relative_to_the_page(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", complete=False)
    res = build_report(root, out=root / "sub" / "page.html", embed=False)
    srcs = re.findall(r'<img src="([^"]+)"', res.html.read_text(encoding="utf-8"))
    assert "../lissajous/figures/lissajous.png" in srcs
    assert all(not s.startswith(("/", "data:")) for s in srcs)
    assert all((res.html.parent / s).is_file() for s in srcs)


def test_the_return_raise_chosen_on_the_arm_is_shown_when_the_run_has_one(tmp_path: Path) -> None:
    import json

    from softarm.report.html import return_path_html

    root = make_run(tmp_path / "run", complete=False)
    assert return_path_html(load_run(root)) == ""  # no stage return_path: no section
    m = json.loads((root / "metrics.json").read_text()) if (root / "metrics.json").is_file() else {}
    m["return_path"] = {
        "chosen_return_bar": 0.5,
        "weights_deg": [1.5, 1.0],
        "candidates": [
            {"return_bar": 0.3, "score": 0.603, "repeat_scores": [0.53, 0.6, 0.8]},
            {"return_bar": 0.5, "score": 0.491, "repeat_scores": [0.88, 0.44, 2.1]},
            {"return_bar": 0.9, "skipped": "outside the model's range <1.6 bar>"},
        ],
    }
    (root / "metrics.json").write_text(json.dumps(m))
    page = build_report(root).html.read_text(encoding="utf-8")
    section = page[page.index("chosen on the arm") :]
    assert "<b>0.5 bar</b>" in section and "0.49" in section and "0.88, 0.44, 2.10" in section
    assert "skipped: outside the model&#x27;s range &lt;1.6 bar&gt;" in section  # escaped
    # with the tie rule: the lowest median's raise and each larger one's p-value are named
    m["return_path"].update({"lowest_score_bar": 0.3, "significance": 0.05})
    m["return_path"]["candidates"][1]["p_vs_lowest"] = 0.5
    (root / "metrics.json").write_text(json.dumps(m))
    page = build_report(root).html.read_text(encoding="utf-8")
    section = page[page.index("chosen on the arm") :]
    assert "The lowest median was 0.3 bar's" in section and "p ≥ 0.05" in section
    assert "<td>0.50</td></tr>" in section  # 0.5 bar's p against 0.3 bar


def test_the_commanded_pressures_are_shown_against_the_limit(tmp_path: Path) -> None:
    import json

    from softarm.report.html import pressure_html

    root = make_run(tmp_path / "run", complete=False)
    assert pressure_html(load_run(root)) == ""  # a run without the record: no lines
    m = json.loads((root / "metrics.json").read_text()) if (root / "metrics.json").is_file() else {}
    m["pressure"] = {
        "limit_bar": 3.0,
        "joint_iterations": {"setpoint_max_bar": 2.99, "clamped_samples": 4, "clamped_records": 2},
        "trials": {
            "setpoint_max_bar": 2.7,
            "clamped_samples": 0,
            "clamped_records": 0,
            "measured_max_bar": 2.61,
        },
        "iteration0": {"setpoint_max_bar": None, "clamped_samples": None, "clamped_records": None},
    }
    (root / "metrics.json").write_text(json.dumps(m))
    page = build_report(root).html.read_text(encoding="utf-8")
    section = page[page.index("against the limit of 3.00 bar") :]
    joint = "joint learning: highest setpoint 2.99 bar; the clip cut 4 samples in 2 iterations"
    assert joint + "</li>" in section  # an older record without the measured pressure
    trials = "trials: highest setpoint 2.70 bar; the clip never cut a setpoint"
    assert trials + "; highest measured 2.61 bar</li>" in section
    assert "iteration-0" not in section[: section.index("</ul>")]  # none ran
