"""Per-trial gain normalisation from the pre-roll hold (softarm.control.trial_gain)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from softarm.control.trial_gain import TrialGain, TrialGainReference


def _hold(h: tuple[float, float], n: int = 25, noise: float = 1e-3, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.asarray(h) + noise * rng.standard_normal((n, 2))


def test_the_first_trial_sets_the_reference_and_a_weaker_gain_raises_the_ratio() -> None:
    ref = TrialGainReference(0.1)
    assert ref.ratio(_hold((0.80, 0.05))) == 1.0 and len(ref.holds) == 1
    # a trial whose gain is 4 % lower needs 1/0.96 of the hold: the ratio is that, to the noise
    rho = ref.ratio(_hold((0.80 / 0.96, 0.05 / 0.96), seed=1))
    assert rho == pytest.approx(1.0 / 0.96, abs=3 * 1e-3 / 0.8)
    # the reference is the mean of the earlier holds
    assert ref.ratio(_hold((0.80, 0.05), seed=2)) == pytest.approx(2 / (1 + 1 / 0.96), abs=4e-3)


def test_the_ratio_is_clipped_and_an_unsteady_or_empty_hold_is_not_used() -> None:
    ref = TrialGainReference(0.05)
    ref.ratio(_hold((0.8, 0.0)))
    assert ref.ratio(_hold((1.2, 0.0), seed=1)) == pytest.approx(1.05)
    assert ref.ratio(_hold((0.4, 0.0), seed=2)) == pytest.approx(0.95)
    # se of the per-sample ratio 0.2 / 0.8 / 5 = 0.05 > 0.05 / 4: not determined
    assert ref.ratio(_hold((0.84, 0.0), noise=0.2, seed=3)) == 1.0
    assert ref.ratio(np.zeros((1, 2))) == 1.0
    with pytest.raises(ValueError, match="trial_gain_max_rel"):
        TrialGainReference(0.0)


def test_the_command_is_continuous_at_the_switch_and_scales_only_the_change() -> None:
    ref = TrialGainReference(0.1)
    ref.holds.append((0.8, 0.0))
    g = TrialGain(ref, (5, 10))
    for k in range(10):
        assert g.apply(k, (0.8 * 1.05, 0.0)) == (0.8 * 1.05, 0.0)  # the hold: untouched
    assert g.apply(10, (0.84, 0.0)) == pytest.approx((0.84, 0.0))  # the switch: continuous
    assert g.rho == pytest.approx(1.05)
    out = g.apply(11, (-0.96, 0.1))  # the move: the change from the switch × ρ
    assert out == pytest.approx((0.84 + 1.05 * (-0.96 - 0.84), 1.05 * 0.1))


def _weak_trial(eta_scale: float, ref: TrialGainReference | None) -> np.ndarray:
    """α [rad] of a 40° move after a 1 s pre-roll on the exact linear fake plant with its
    actuation gain η scaled by ``eta_scale`` (the stand-in model is exact at scale 1)."""
    from dataclasses import replace

    from tests.control._control_standin import StandInModel

    from softarm.backends.fake import FakeBackend
    from softarm.control import trajectories as tr
    from softarm.control.tuning import tuned_config
    from softarm.runner import run
    from softarm.tasks.tracking import TrackingPolicy, prepend_hold, start_setpoints

    model = StandInModel()
    pa, pb = (model.axis_params(a, 1.0) for a in ("alpha", "beta"))
    fake = FakeBackend(replace(pa, eta=pa.eta * eta_scale), replace(pb, eta=pb.eta * eta_scale))
    move = tr.return_move(20.0, -20.0, duration_s=0.4, hold_after_s=0.4, pbar_bar=1.0, dt_s=0.02)
    full = prepend_hold(move, 50)
    full = replace(full, phases=(tr.Phase("preroll", 0, 50), *full.phases))
    fb = tuned_config(model, 8.0)
    pol = TrackingPolicy(model, fb, full, gain_reference=ref)
    log = run(fake, pol, full.n_samples, start_setpoints(model, full, fb), settle_s=1.0)
    return np.asarray(log.measured["alpha_rad"][50:])


def test_a_weaker_trial_tracks_as_the_reference_trial_once_normalised() -> None:
    # linear plant and controller: with ρ = 1/0.95 from the hold the torque of the move is the
    # reference trial's exactly (module doc), so the angles agree to the integration error
    ref = TrialGainReference(0.1)
    nominal = _weak_trial(1.0, ref)
    normalised = _weak_trial(0.95, ref)
    plain = _weak_trial(0.95, None)
    off_plain = float(np.max(np.abs(plain - nominal)))
    off_norm = float(np.max(np.abs(normalised - nominal)))
    assert off_plain > np.radians(0.2)  # 5 % less gain is seen in the move …
    assert off_norm < 0.05 * off_plain  # … and the normalisation removes it


def test_a_saved_reference_is_continued_with_the_current_clip(tmp_path: Path) -> None:
    from softarm.control.trial_gain import load_reference, save_reference

    ref = TrialGainReference(0.1)
    ref.ratio(_hold((0.80, 0.05)))
    ref.ratio(_hold((0.84, 0.05), seed=1))
    save_reference(tmp_path / "ref.json", ref)
    again = load_reference(tmp_path / "ref.json", 0.05)
    assert again is not None and again.max_rel == 0.05
    assert again.holds == ref.holds  # JSON keeps the floats exactly
    # the next trial is normalised to the saved trials' mean gain, not set as a new reference
    rho = again.ratio(_hold((0.82 / 0.97, 0.05 / 0.97), seed=2))
    assert rho == pytest.approx(1 / 0.97, abs=3e-3)
    fresh = load_reference(tmp_path / "none.json", 0.1)
    assert fresh is not None and fresh.holds == []
    assert load_reference(tmp_path / "ref.json", 0.0) is None  # normalisation off
    for bad in (
        '{"holds_bar": [[0.8]]}',
        '{"holds_bar": [[0.8, NaN]]}',
        '{"holds_bar": [[0.8, "1"]]}',
        '{"holds_bar": [[true, 0.1]]}',
        "{}",
        "[1",
    ):
        (tmp_path / "bad.json").write_text(bad)
        with pytest.raises(ValueError, match=r"bad\.json: holds_bar"):
            load_reference(tmp_path / "bad.json", 0.1)


def test_a_frozen_reference_normalises_without_adding() -> None:
    ref = TrialGainReference(0.1)
    ref.ratio(_hold((0.80, 0.05)))
    ref.ratio(_hold((0.84, 0.05), seed=1))
    assert len(ref.holds) == 2
    ref.frozen = True
    rho = [ref.ratio(_hold((0.82 / 0.97, 0.05 / 0.97), seed=s)) for s in (2, 3)]
    assert rho == pytest.approx([1 / 0.97] * 2, abs=3e-3)  # both against the same two holds
    assert len(ref.holds) == 2


def test_the_trials_after_learning_share_the_learnt_reference(tmp_path: Path) -> None:
    """The pipeline's trials continue the joint learning's reference (saved in ``joint/``),
    and every policy of the trials normalises against that one state."""
    from tests.test_track_cli import _model

    from softarm import pipeline
    from softarm.control.trial_gain import save_reference
    from softarm.model.lpv import LPVModel
    from softarm.pipeline.errors import UserError
    from softarm.pipeline.pick_and_place import GAIN_REFERENCE, _gain_reference
    from softarm.simconfig import load_config
    from softarm.tasks import track_experiment as te
    from softarm.tasks.policy_factory import policy_factory

    cfg = load_config(overrides=["control.trial_gain_max_rel=0.1"]).stack()
    ref = TrialGainReference(0.1, [(0.8, 0.05), (0.82, 0.05)])
    save_reference(tmp_path / GAIN_REFERENCE, ref)
    loaded = _gain_reference(cfg, tmp_path)
    assert loaded is not None and loaded.holds == ref.holds
    model = LPVModel.load(_model(tmp_path / "model.json"))
    cycle = pipeline.build_cycle(cfg, model)
    make = policy_factory(cfg, model, te.feedback_config(cfg, model), cycle, gain_reference=loaded)
    assert make is not None
    zero = {a: np.zeros(cycle.trajectory.n_samples) for a in ("alpha", "beta")}
    gains = [make(zero).gain for _ in range(2)]
    assert all(g is not None and g.reference is loaded for g in gains)
    (tmp_path / GAIN_REFERENCE).write_text("{}")
    with pytest.raises(UserError, match="holds_bar"):
        _gain_reference(cfg, tmp_path)


def test_the_joint_learning_saves_one_hold_per_iteration_and_the_trials_keep_it(
    tmp_path: Path,
) -> None:
    """A short pick-and-place run with the normalisation on: ``joint/gain_reference.json``
    holds one hold per joint iteration (saved after each, beside the driver's state), and the
    trials after learning leave it as it was (frozen)."""
    import json

    from tests.test_pick_place_kill import FAST, _model
    from typer.testing import CliRunner

    from softarm.cli import app

    fast = list(FAST)
    fast[fast.index("--iterations") + 1] = "2"  # two joint updates
    out = tmp_path / "run"
    args = ["pick-and-place", "--model", str(_model(tmp_path / "m.json")), "--out", str(out)]
    args += ["--trials", "2", *fast, "--set", "control.trial_gain_max_rel=0.1"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    joint = out / "joint"
    iterations = (joint / "iterations.jsonl").read_text().splitlines()
    holds = json.loads((joint / "gain_reference.json").read_text())["holds_bar"]
    assert len(iterations) == 3 and len(holds) == len(iterations)  # warm start + 2 updates
    assert json.loads((joint / "gain_reference.json").read_text())["trials"] == 3
    assert np.all(np.isfinite(holds))
    trials = (out / "trials" / "manifest.jsonl").read_text().splitlines()
    assert len(trials) == 2
    p = json.loads((out / "metrics.json").read_text())["pressure"]  # every cycle's setpoints
    assert p["limit_bar"] == 3.0
    for part, lines in (("joint_iterations", iterations), ("trials", trials)):
        recs = [json.loads(x)["pressure"] for x in lines]  # the summary is over the records
        assert p[part]["setpoint_max_bar"] == max(r["setpoint_max_bar"] for r in recs)
        assert p[part]["clamped_samples"] == sum(r["clamped_samples"] for r in recs)
        assert p[part]["setpoint_max_bar"] > 1.0  # a bellows above p̄_lo holds the pose


def test_a_resume_notes_a_reference_saved_at_another_count(tmp_path: Path) -> None:
    from softarm.control.trial_gain import resume_note, save_reference

    path = tmp_path / "ref.json"
    assert resume_note(path, 3) is None  # nothing saved yet
    ref = TrialGainReference(0.1, [(0.8, 0.05)] * 3)
    save_reference(path, ref, 3)
    assert resume_note(path, 3) is None
    note = resume_note(path, 4)
    assert note is not None and "saved after 3 trials" in note and "resumes after 4" in note
    save_reference(path, ref)  # no count (an older file): nothing to compare
    assert resume_note(path, 4) is None
