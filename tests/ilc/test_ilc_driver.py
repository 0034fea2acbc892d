"""Learning driver: certificate gate, bad trials, clamping, divergence guard, durable resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ilc_cases import DT, N, serial_output

from softarm.ilc import (
    AxisProblem,
    CertificateError,
    DriverConfig,
    ILCWeights,
    LearningAborted,
    LearningDriver,
    NormOptimalILC,
    RunDirectoryExists,
    TrialOutcome,
    certify,
    output_window,
)
from softarm.ilc.storage import StorageError, read_records

HERE = Path(__file__).parent


def setup(plant, P, reference, true_P=None):
    w = ILCWeights.create(N, DT, 1.0, 1e-2, 1e-5)
    solver = NormOptimalILC.from_system(plant, w)
    Q, L = solver.learning_matrices()
    Pt = P if true_P is None else true_P
    cert = certify(Q, L, {"true": Pt})
    axes = {"a": AxisProblem(output_window(reference, N), solver)}

    def outputs(u):
        return {"a": serial_output(Pt, reference, u["a"])}

    return axes, cert, outputs


def plain_trial(outputs):
    return lambda u, index: TrialOutcome(outputs(u))


def test_certificate_gate(plant, P, reference, tmp_path):
    axes, _cert, outputs = setup(plant, P, reference)
    cfg = DriverConfig(n_trials=2)
    with pytest.raises(CertificateError, match="no certificate"):
        LearningDriver(axes, plain_trial(outputs), tmp_path / "a", cfg, None)
    _, bad, _ = setup(plant, P, reference, true_P=-P)
    with pytest.raises(CertificateError, match="not certified"):
        LearningDriver(axes, plain_trial(outputs), tmp_path / "b", cfg, {"a": bad})
    d = LearningDriver(
        axes, plain_trial(outputs), tmp_path / "c", cfg, {"a": bad}, override_certificate=True
    )
    assert json.loads((tmp_path / "c" / "driver.json").read_text())["override_certificate"]
    d.run()
    assert not (tmp_path / "a").exists()  # refused before anything was written


def test_bad_trials_are_skipped_and_masked_samples_do_not_learn(plant, P, reference, tmp_path):
    axes, cert, outputs = setup(plant, P, reference)
    calls = []

    def trial(u, index):
        calls.append({k: v.copy() for k, v in u.items()})
        i = len(calls)
        y = outputs(u)
        if i == 2:
            return TrialOutcome(y, valid=False, info={"reason": "protective stop"})
        if i == 3:
            return TrialOutcome({"a": np.where(np.arange(N) == 5, np.nan, y["a"])})
        if i == 4:
            return TrialOutcome(y, mask={"a": np.arange(N) < N // 2})  # 50 % masked
        if i == 5:
            return TrialOutcome(y, mask={"a": np.arange(N) != 40})
        return TrialOutcome(y)

    d = LearningDriver(axes, trial, tmp_path, DriverConfig(n_trials=6), {"a": cert})
    d.run()
    actions = [h["action"] for h in d.state.history]
    assert actions == ["update", "skip", "skip", "skip", "update", "update"]
    assert d.state.n_invalid == 3
    assert d.state.history[1]["info"] == {"reason": "protective stop"}
    for i in (2, 3, 4):  # the same correction is retried after each skip
        np.testing.assert_array_equal(calls[i]["a"], calls[1]["a"])
    u = calls[4]["a"]
    e = output_window(reference, N) - outputs({"a": u})["a"]
    e[40] = 0.0  # masked sample: no learning signal
    np.testing.assert_array_equal(calls[5]["a"], axes["a"].solver.update(u, e))
    e_full = output_window(reference, N) - outputs({"a": u})["a"]
    assert not np.allclose(calls[5]["a"], axes["a"].solver.update(u, e_full))


def test_consecutive_bad_trials_abort_with_state_saved(plant, P, reference, tmp_path):
    axes, cert, outputs = setup(plant, P, reference)
    cfg = DriverConfig(n_trials=10, max_consecutive_invalid=3)
    d = LearningDriver(
        axes, lambda u, index: TrialOutcome(outputs(u), valid=False), tmp_path, cfg, cert
    )
    with pytest.raises(LearningAborted):
        d.run()
    assert [r["trial"] for r in read_records(tmp_path / "manifest.jsonl")] == [1, 2, 3]


def test_correction_is_clamped(plant, P, reference, tmp_path):
    axes, cert, outputs = setup(plant, P, reference)
    bound = np.radians(2.0)
    cfg = DriverConfig(n_trials=5, correction_bound=bound)
    d = LearningDriver(axes, plain_trial(outputs), tmp_path, cfg, cert)
    d.run()
    assert np.max(np.abs(d.corrections["a"])) == pytest.approx(bound)
    assert all(h["clamped"] > 0 for h in d.state.history)


def test_divergence_guard_reverts_to_best_and_slows_learning(plant, P, reference, tmp_path):
    # A sign-flipped true plant makes every update increase the error (certificate overridden).
    axes, cert, outputs = setup(plant, P, reference, true_P=-P)
    calls = []

    def trial(u, index):
        calls.append(u["a"].copy())
        return TrialOutcome(outputs(u))

    cfg = DriverConfig(n_trials=4, du_scale_factor=4.0, correction_bound=100.0)  # no clamping
    d = LearningDriver(axes, trial, tmp_path, cfg, cert, override_certificate=True)
    d.run()
    h = d.state.history
    n = [r["error_norm"] for r in h]
    assert n[1] > 1.1 * n[0] and n[2] > 1.1 * n[1]
    assert [r["action"] for r in h[:3]] == ["update", "update", "revert"]
    assert d.state.best_trial == 1 and d.state.du_scale == 4.0 and d.state.n_reverts == 1
    np.testing.assert_array_equal(calls[3], calls[0])  # trial 4 runs the best correction
    w_du = d.solvers["a"].weights.w_du.diag
    np.testing.assert_array_equal(w_du, 4.0 * axes["a"].solver.weights.w_du.diag)


def test_run_dir_not_overwritten_without_force(plant, P, reference, tmp_path):
    axes, cert, outputs = setup(plant, P, reference)
    cfg = DriverConfig(n_trials=2)
    LearningDriver(axes, plain_trial(outputs), tmp_path, cfg, cert).run()
    with pytest.raises(RunDirectoryExists):
        LearningDriver(axes, plain_trial(outputs), tmp_path, cfg, cert)
    d = LearningDriver(axes, plain_trial(outputs), tmp_path, cfg, cert, force=True)
    assert d.state.trial == 0 and read_records(tmp_path / "manifest.jsonl") == []


def test_resume_in_process_equals_uninterrupted(plant, P, reference, tmp_path):
    axes, cert, outputs = setup(plant, P, reference)
    full = LearningDriver(axes, plain_trial(outputs), tmp_path / "full", DriverConfig(9), cert)
    full.run()
    LearningDriver(axes, plain_trial(outputs), tmp_path / "part", DriverConfig(4), cert).run()
    with open(tmp_path / "part" / "manifest.jsonl", "ab") as fh:
        fh.write(b'{"trial": 5, "act')  # a line cut by a crash: must not count
    part = LearningDriver(
        axes, plain_trial(outputs), tmp_path / "part", DriverConfig(9), cert, resume=True
    )
    assert part.state.trial == 4
    part.run()
    assert part.state == full.state
    assert (tmp_path / "part" / "manifest.jsonl").read_bytes().endswith(b"\n")


def test_tampered_state_is_detected(plant, P, reference, tmp_path):
    axes, cert, outputs = setup(plant, P, reference)
    LearningDriver(axes, plain_trial(outputs), tmp_path, DriverConfig(2), cert).run()
    f = tmp_path / "states" / "trial_00002.json"
    f.write_text(f.read_text().replace('"trial":2', '"trial":3'))
    with pytest.raises(StorageError, match="checksum"):
        LearningDriver(axes, plain_trial(outputs), tmp_path, DriverConfig(3), cert, resume=True)


def child(run_dir: Path, n: int, delay: float, resume: bool) -> subprocess.Popen[bytes]:
    args = [sys.executable, str(HERE / "driver_child.py"), str(run_dir), str(n), str(delay)]
    return subprocess.Popen([*args, "1" if resume else "0"], cwd=HERE)


def wait_lines(path: Path, n: int, proc: subprocess.Popen[bytes], timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while len(read_records(path)) < n:
        assert proc.poll() is None, "child ended before it was killed"
        assert time.monotonic() - t0 < timeout, "child too slow"
        time.sleep(0.01)


def final_state(run_dir: Path) -> tuple[list[dict], dict]:
    recs = read_records(run_dir / "manifest.jsonl")
    return recs, json.loads((run_dir / recs[-1]["state"]).read_text())


def test_sigkill_mid_run_then_resume_equals_uninterrupted_run(tmp_path):
    n = 12
    ref = child(tmp_path / "ref", n, 0.0, False)
    assert ref.wait(timeout=120) == 0
    run = tmp_path / "killed"
    manifest = run / "manifest.jsonl"
    for kill_after, resume in ((3, False), (7, True)):
        p = child(run, n, 0.1, resume)
        wait_lines(manifest, kill_after, p)
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        assert p.returncode == -signal.SIGKILL
        assert len(read_records(manifest)) < n
    done = child(run, n, 0.0, True)
    assert done.wait(timeout=120) == 0
    recs, state = final_state(run)
    ref_recs, ref_state = final_state(tmp_path / "ref")
    assert [r["trial"] for r in recs] == list(range(1, n + 1))  # none lost, none repeated
    assert recs == ref_recs
    assert state == ref_state  # corrections, best, metrics history: bit-identical
    assert (
        state["history"][-1]["axes"]["alpha"]["rms_deg"]
        < state["history"][0]["axes"]["alpha"]["rms_deg"]
    )


def test_ilc_never_imports_the_twin():
    import ast

    src = Path(__file__).parents[2] / "src" / "softarm" / "ilc"
    for f in src.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            assert not any("twin" in m.split(".") for m in names), f"{f.name} imports {names}"
    code = "import sys, softarm.ilc; print(any(m.startswith('softarm.twin') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_initial_correction_is_the_first_trial_input_also_on_an_empty_resume(
    plant, P, reference, tmp_path
):
    axes, cert, outputs = setup(plant, P, reference)
    seen = []

    def trial(u, index):
        seen.append(u["a"].copy())
        return TrialOutcome(outputs(u))

    u0 = {"a": np.full(N, 0.01)}
    LearningDriver(axes, trial, tmp_path, DriverConfig(1), cert, initial_correction=u0)
    (tmp_path / "manifest.jsonl").write_bytes(b'{"trial": 1')  # killed during the first line
    d = LearningDriver(
        axes, trial, tmp_path, DriverConfig(1), cert, resume=True, initial_correction=u0
    )
    d.run()
    np.testing.assert_array_equal(seen[0], u0["a"])
    assert [r["trial"] for r in read_records(tmp_path / "manifest.jsonl")] == [1]
