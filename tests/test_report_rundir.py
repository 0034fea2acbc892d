"""Report: a synthetic run directory (shared by the report tests) and reading it back.

The synthetic directory has every file of a pick-and-place run with made-up but plausible
content, so the report tests run in seconds without simulating.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from softarm.report.rundir import NOT_IN_RUN, dig, load_paper_figures, load_run, number
from softarm.results import save_signals
from softarm.runner import RunLog

SCENE = {
    "object_mass_kg": 0.2,
    "pick_alpha_deg": -30.0,
    "pick_beta_deg": 0.0,
    "object_face_radius_m": 0.351,
    "tray_slot_halfwidth_deg": 4.0,
    "tray_halfwidth_deg": 12.0,
    "tray_rim_deg": 5.0,
    "place_alpha_deg": 30.0,
    "place_beta_deg": 0.0,
    "box_drop_m": 0.08,
    "box_halfwidth_m": 0.05,
}

FIGURE_FILES = {
    "lissajous": ["lissajous.png"],
    "identify": ["bode_alpha.png", "bode_beta.png", "params_alpha.png", "params_beta.png"],
    "track": ["tracking.png"],
    "learn_carry": ["iterations.png", "convergence.png"],
    "learn_return": ["iterations.png", "convergence.png"],
    "learn_pick": ["iterations.png", "convergence.png"],
    "joint": ["cycle.png", "convergence.png"],
}


def _ramp(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


def synthetic_cycle(rate_hz: float = 50.0, cycle_s: float = 2.78) -> RunLog:
    """A made-up final cycle: pick at α = −30°, carry to +30°, release, return."""
    t = np.arange(0.0, cycle_s, 1.0 / rate_hz)
    alpha = np.radians(-30 + 60 * _ramp(t, 0.5, 1.1) - 60 * _ramp(t, 1.6, 1.9))
    beta = np.radians(8 * (_ramp(t, 0.35, 0.5) - _ramp(t, 0.9, 1.2)))
    radius = 0.3479 + 0.006 * (_ramp(t, 0.05, 0.3) - _ramp(t, 0.35, 0.5))
    attached = ((t >= 0.3) & (t < 1.55)).astype(float)
    truth = {
        "alpha_rad": alpha,
        "beta_rad": beta,
        "tip_alpha_rad": alpha + 0.002 * np.sin(20 * t),
        "tip_beta_rad": beta,
        "radius_m": radius,
        "attached": attached,
        "collision": np.zeros_like(t),
        "load_kg": 0.2 * attached,
    }
    return RunLog(time_s=t, measured={"alpha_rad": alpha, "beta_rad": beta}, truth=truth)


def _png(path: Path, color: tuple[int, int, int]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = Image.new("RGB", (240, 120), (255, 255, 255))
    img.paste(color, (20, 20, 220, 100))
    img.save(path)


def _learn_metrics(rms0: float, max0: float, n: int) -> dict[str, object]:
    decay = np.exp(-0.3 * np.arange(n + 1))
    return {
        "iterations": n,
        "rms_error_deg": {"alpha": list(rms0 * decay), "beta": list(0.5 * rms0 * decay)},
        "max_error_deg": {"alpha": list(max0 * decay), "beta": list(0.5 * max0 * decay)},
    }


def make_run(root: Path, complete: bool = True) -> Path:
    """Write a synthetic run directory at ``root``; ``complete=False`` leaves parts out
    (no joint/, no trials/, no top-level metrics, no learn_pick/, no identify figures)."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "config.yaml").write_text(yaml.safe_dump({"twin": {"scene": SCENE}}))
    (root / "provenance.json").write_text(json.dumps({"seed": 0, "git_revision": "abc123"}))
    parts: dict[str, dict[str, object]] = {
        "lissajous": {
            "pbar_bar": 1.05,
            "cross_coupling": {"alpha_from_beta": 0.006, "beta_from_alpha": 0.007},
            "repeatability_deg": {"rms": 0.076, "max": 0.22},
        },
        "identify": {
            "axes": {
                a: {
                    "pbar_bar": [1.0, 1.05, 1.1, 1.15, 1.2],
                    "resonance_hz": [5.5, 5.6, 5.7, 5.8, 5.9],
                    "resonance_increasing": True,
                    "k_linear_r2": 0.98,
                    "k_line": {"slope_nm_rad_per_bar": 4.3, "intercept_nm_rad": 4.65},
                }
                for a in ("alpha", "beta")
            },
            "holdout_frf_max_rel_error_fitted_band": 0.204,
            "holdout": {"axes": {a: {"median_rel_error": 0.05} for a in ("alpha", "beta")}},
        },
        "track": {
            "trajectory": "carry",
            "mass_kg": 0.2,
            "rms_error_deg_with_load": {"alpha": 7.7, "beta": 1.87},
            "max_error_deg_with_load": {"alpha": 23.0, "beta": 5.77},
            "rms_error_deg_no_load": {"alpha": 7.79, "beta": 1.96},
            "max_error_deg_no_load": {"alpha": 23.6, "beta": 6.27},
        },
        "learn_carry": _learn_metrics(7.7, 23.0, 10),
        "learn_return": _learn_metrics(11.1, 40.2, 10),
        "learn_pick": _learn_metrics(0.8, 1.8, 10),
        "joint": _learn_metrics(1.0, 4.0, 12),
    }
    dropped = {"joint", "learn_pick", "trials"} if not complete else set()
    colors = [(31, 78, 121), (217, 130, 43), (60, 140, 60), (150, 40, 40)]
    for k, (name, metrics) in enumerate(parts.items()):
        if name in dropped:
            continue
        (root / name).mkdir(exist_ok=True)
        (root / name / "metrics.json").write_text(json.dumps(metrics))
        if name == "identify" and not complete:
            continue
        for j, fig in enumerate(FIGURE_FILES[name]):
            _png(root / name / "figures" / fig, colors[(k + j) % len(colors)])
    if not complete:
        return root
    save_signals(root / "joint" / "final_cycle.h5", synthetic_cycle(), {"experiment": "joint"})
    save_signals(root / "joint" / "warm_start_cycle.h5", synthetic_cycle())
    trials = [
        {"index": i, "success": i != 7, "cause": None if i != 7 else "missed_box"}
        for i in range(20)
    ]
    (root / "trials").mkdir()
    (root / "trials" / "manifest.jsonl").write_text(
        "".join(json.dumps(t) + "\n" for t in trials) + '{"index": 20, "succ'  # torn last line
    )
    top = {
        "trials": 20,
        "successes": 19,
        "failures": {"missed_box": 1},
        "cycle_time_s": 2.78,
        "pipeline_seconds": 251.0,
        "learning": parts["joint"],
        "eject_max_error_deg": {"alpha": 0.41, "beta": 0.62},
        "iteration0_success_rate": 0.0,
    }
    (root / "metrics.json").write_text(json.dumps(top))
    return root


def test_paper_figures_are_packaged_with_their_source() -> None:
    paper = load_paper_figures()
    assert "Zughaibi" in paper["source"]
    assert dig(paper, "pick_and_place", "cycle_s", "value") == 2.78
    assert dig(paper, "pick_and_place", "image_sequence_times_s", "value") == [0, 1.02, 1.57, 1.89]


def test_load_run_reads_every_part(tmp_path: Path) -> None:
    run = load_run(make_run(tmp_path / "run"))
    assert run.metrics is not None and run.metrics["trials"] == 20
    assert all(run.part(n) is not None for n in ("lissajous", "identify", "track", "joint"))
    assert run.trials is not None and len(run.trials) == 20  # the torn line is skipped
    assert run.scene() == SCENE
    r = run.final_cycle_radius_m()
    assert r is not None and abs(r[0] - 0.3479) < 1e-6 and abs(r[1] - 0.3539) < 1e-4


def test_load_run_of_an_empty_directory_never_raises(tmp_path: Path) -> None:
    (tmp_path / "identify").mkdir()
    (tmp_path / "identify" / "metrics.json").write_text("{not json")
    (tmp_path / "metrics.json").write_text("[1, 2]")  # not an object
    run = load_run(tmp_path)
    assert run.metrics is None and run.part("identify") is None and run.trials is None
    assert run.final_cycle() is None and run.final_cycle_radius_m() is None
    assert run.scene() is None and run.figure("lissajous/figures/lissajous.png") is None


def test_dig_and_number() -> None:
    d = {"a": {"b": [1.0, 2.0]}}
    assert dig(d, "a", "b", -1) == 2.0
    assert dig(d, "a", "x") is None and dig(d, "a", "b", 5) is None and dig(None, "a") is None
    assert number(True) is None and number(float("nan")) is None and number("1") is None
    assert number(3) == 3.0
    assert NOT_IN_RUN == "not in this run"
