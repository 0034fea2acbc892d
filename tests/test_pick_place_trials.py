"""Trial manifest and resume, outcome summary, grip-scheduled load, CLI exit codes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm.backends.base import Measurement
from softarm.cli import app
from softarm.config import PickAndPlace
from softarm.control.feedback import FeedbackConfig
from softarm.ilc import TrialOutcome
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.tasks import cycle as cy
from softarm.tasks import pick_and_place as pp

DT = 0.02  # the default outer period (timing.outer_rate_hz = 50)


class _StubTrial:
    """Stands in for a CycleTrial: records the indices it ran; fails on chosen ones."""

    def __init__(self, fail: dict[int, str] | None = None) -> None:
        self.index = 0
        self.ran: list[int] = []
        self.fail = fail or {}

    def run(self, correction: Any, index: int) -> tuple[TrialOutcome, dict[str, Any]]:
        self.index = index
        self.ran.append(self.index)
        cause = self.fail.get(self.index)
        e = {"alpha": 0.1 * (self.index % 7), "beta": 0.2}
        rec = {
            "index": self.index,
            "success": cause is None,
            "cause": cause,
            "eject_max_error_deg": e,
            "post_eject_max_error_deg": e,
            "landing_offset_m": None,
        }
        return TrialOutcome({}), rec


def test_trials_resume_without_duplicates(tmp_path: Path) -> None:
    man = tmp_path / "trials" / "manifest.jsonl"
    man.parent.mkdir()
    first = _StubTrial()
    pp.run_trials(first, {}, 4, 100, man)  # type: ignore[arg-type]
    assert first.ran == [100, 101, 102, 103]
    again = _StubTrial()
    recs = pp.run_trials(again, {}, 7, 100, man)  # type: ignore[arg-type]
    assert again.ran == [104, 105, 106]  # continues, never repeats a completed trial
    assert [r["trial"] for r in recs] == list(range(7))
    lines = [json.loads(x) for x in man.read_text().splitlines()]
    assert [r["trial"] for r in lines] == list(range(7))
    done = _StubTrial()
    pp.run_trials(done, {}, 7, 100, man)  # type: ignore[arg-type]
    assert done.ran == []


def test_torn_last_line_is_ignored_and_rerun(tmp_path: Path) -> None:
    man = tmp_path / "manifest.jsonl"
    pp.run_trials(_StubTrial(), {}, 2, 0, man)  # type: ignore[arg-type]
    with open(man, "a", encoding="utf-8") as f:
        f.write('{"trial": 2, "succ')
    t = _StubTrial()
    pp.run_trials(t, {}, 3, 0, man)  # type: ignore[arg-type]
    assert t.ran == [2]


def test_inconsistent_manifest_is_refused(tmp_path: Path) -> None:
    man = tmp_path / "manifest.jsonl"
    man.write_text('{"trial": 1, "success": true}\n')
    with pytest.raises(ValueError, match="expected 0"):
        pp.run_trials(_StubTrial(), {}, 3, 0, man)  # type: ignore[arg-type]


def test_summary_counts_causes_and_runs() -> None:
    t = _StubTrial({2: "missed_box", 5: "tray_collision", 6: "missed_box"})
    recs = []
    for i in range(10):
        recs.append(t.run({}, i)[1])
    s = pp.summarize(recs)
    assert s["trials"] == 10 and s["successes"] == 7
    assert s["failures"] == {"missed_box": 2, "tray_collision": 1}
    assert s["max_consecutive_successes"] == 3  # trials 7, 8, 9
    # (E) errors over the successful trials (0.1 × index mod 7: worst 0.4 at trial 4); the failed
    # trial 6 holds the worst of all trials
    assert s["eject_max_error_deg_worst"]["alpha"] == pytest.approx(0.4)
    assert s["eject_max_error_deg_mean"]["alpha"] == pytest.approx(1.1 / 7)
    assert s["eject_max_error_deg_worst_all_trials"]["alpha"] == pytest.approx(0.6)
    assert pp.summarize([])["eject_max_error_deg_worst"] is None


def test_converged_rule() -> None:
    def h(v: float) -> dict[str, Any]:
        return {"valid": True, "axes": {"alpha": {"rms_deg": v}, "beta": {"rms_deg": 0.0}}}

    falling = [h(1.0 / (k + 1)) for k in range(6)]
    flat = [h(1.0), h(0.5), h(0.499), h(0.498), h(0.4975)]
    assert not pp.converged(falling, 0.01)
    assert pp.converged(flat, 0.01)
    assert not pp.converged(flat, 0.0)


def _model() -> LPVModel:
    def poly(v: float) -> ParamPolynomial:
        return ParamPolynomial((v,), None)

    ax = AxisModel(eta=poly(8.5), T=poly(0.01), d=poly(0.1), k=poly(1.0))
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)


def _meas(step: int, vac: float) -> Measurement:
    return Measurement(
        step * 20, step * 0.02, step, step * 0.02, -0.5236, 0.0, True, vacuum_bar=vac
    )


def test_grip_scheduled_load_follows_the_measured_vacuum() -> None:
    model = _model()
    c = cy.build_cycle(PickAndPlace(), 0.2, (1.0, 1.2), dt_s=DT)
    fb = FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0)
    pol = pp.GripScheduledPolicy(
        model, fb, c.trajectory, None, c.vacuum, 3.0, load_kg=0.2,
        release_start=c.trajectory.phase("E").start, grip_on_bar=-0.2, grip_off_bar=-0.1,
        ramp_steps=5,
    )  # fmt: skip
    masses = []
    vac = [-0.05] * 10 + [-0.3] * 10 + [-0.15] * 3 + [0.0] * 4
    for k, v in enumerate(vac):
        _, info = pol.command(k, k * 0.02, _meas(k, v))
        masses.append(info["mass_kg"])
    m = np.array(masses)
    assert np.all(m[:10] == 0.0)  # open cup: no grip
    assert m[10] == 0.0 and m[15] == pytest.approx(0.2)  # min-jerk ramp over 5 steps
    assert np.all(np.diff(m[10:16]) > 0) and float(np.max(np.diff(m[10:16]))) <= 1.875 * 0.2 / 5
    assert np.all(m[20:23] == pytest.approx(0.2))  # hysteresis: −0.15 bar keeps the grip
    assert np.all(m[23:] == 0.0)  # released above −0.1 bar


runner = CliRunner()


def test_cli_bad_inputs_exit_2(tmp_path: Path) -> None:
    res = runner.invoke(app, ["pick-and-place", "--model", str(tmp_path / "no.json"),
                              "--out", str(tmp_path / "a")])  # fmt: skip
    assert res.exit_code == 2 and "--model" in res.output
    res = runner.invoke(app, ["pick-and-place", "--resume", "--out", str(tmp_path / "b")])
    assert res.exit_code == 2 and "--resume" in res.output
    res = runner.invoke(
        app,
        ["pick-and-place", "--out", str(tmp_path / "c"), "--set", "pick_and_place.cycle_s=1.5"],
    )
    assert res.exit_code == 2 and "cycle_s" in res.output
    res = runner.invoke(app, ["pick-and-place", "--trials", "-3", "--out", str(tmp_path / "d")])
    assert res.exit_code == 2
    res = runner.invoke(
        app, ["pick-and-place", "--out", str(tmp_path / "e"), "--set", "pick_and_place.eject_s=1"]
    )
    assert res.exit_code == 2 and "eject_s" in res.output
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "x").write_text("x")
    res = runner.invoke(app, ["pick-and-place", "--out", str(tmp_path / "f")])
    assert res.exit_code == 2 and "--force" in res.output


@pytest.mark.slow
def test_pipeline_end_to_end_on_the_twin(tmp_path: Path) -> None:
    """Whole pipeline, shortened (identification included); layout and metrics keys."""
    out = tmp_path / "run"
    args = ["pick-and-place", "--out", str(out), "--trials", "3", "--iterations", "2",
            "--set", "learning.iterations=2", "--set", "learning.repeats=2",
            "--set", "pick_and_place.iteration0_trials=2"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    for key in ("trials", "successes", "failures", "cycle_time_s", "pipeline_seconds",
                "learning", "eject_max_error_deg", "iteration0_success_rate"):  # fmt: skip
        assert key in m
    assert m["trials"] == 3 and m["cycle_time_s"] == pytest.approx(2.78)
    for f in ("lissajous/metrics.json", "identify/model.json", "track/figures/tracking.png",
              "learn_carry/metrics.json", "learn_return/metrics.json", "learn_pick/metrics.json",
              "joint/figures/cycle.png", "joint/final_cycle.h5", "joint/warm_start_cycle.h5",
              "trials/manifest.jsonl"):  # fmt: skip
        assert (out / f).is_file(), f
    assert len((out / "trials" / "manifest.jsonl").read_text().splitlines()) == 3
    res = runner.invoke(app, [*args[:4], "5", *args[5:], "--resume"])
    assert res.exit_code == 0, res.output
    lines = [json.loads(x) for x in (out / "trials" / "manifest.jsonl").read_text().splitlines()]
    assert [r["trial"] for r in lines] == [0, 1, 2, 3, 4]  # a finished run is extended


def test_warm_start_from_resamples_the_learnt_correction(tmp_path: Path) -> None:
    from softarm.cli_common import UserError
    from softarm.config import config_to_dict
    from softarm.pipeline import resampled_correction
    from softarm.results import write_config, write_json
    from softarm.simconfig import load_config

    src = tmp_path / "src"
    old_cfg = load_config()
    old = cy.build_cycle(old_cfg.pick_and_place, 0.2, (1.0, 1.2), dt_s=DT).with_preroll(1.0)
    n = old.trajectory.n_samples
    u = np.sin(np.linspace(0.0, 3.0, n))
    write_config(src / "config.yaml", config_to_dict(old_cfg))
    write_json(src / "joint" / "learnt_correction.json", {"trial": 3, "alpha": u, "beta": -u})
    new_cfg = load_config(overrides=["pick_and_place.time_scale=0.8"])
    new = cy.build_cycle(new_cfg.pick_and_place, 0.2, (1.0, 1.2), dt_s=DT).with_preroll(1.0)
    got = resampled_correction(src, new)
    assert new.trajectory.n_samples < n and got["alpha"].size == new.trajectory.n_samples
    for name in ("carry", "eject", "return"):  # phase ends map onto phase ends
        k_old, k_new = old.trajectory.phase(name).stop - 1, new.trajectory.phase(name).stop - 1
        assert (
            got["alpha"][k_new] == pytest.approx(u[k_old])
            and got["beta"][k_new] == -got["alpha"][k_new]
        )
    write_json(src / "joint" / "learnt_correction.json", {"alpha": u[:-1], "beta": u[:-1]})
    with pytest.raises(UserError, match="length"):
        resampled_correction(src, new)
    with pytest.raises(UserError, match="no learnt"):
        resampled_correction(tmp_path / "none", new)


def test_cli_warm_start_from_without_joint_exits_2(tmp_path: Path) -> None:
    res = runner.invoke(
        app, ["pick-and-place", "--out", str(tmp_path / "r"), "--warm-start-from", str(tmp_path)]
    )
    assert res.exit_code == 2 and "--warm-start-from" in res.output
