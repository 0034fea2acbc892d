"""Lifted-model correction from the trials (causal Broyden, softarm.ilc.broyden)."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_cases import DT, N, serial_output, smooth_reference

from softarm.ilc import (
    AxisProblem,
    DriverConfig,
    ILCWeights,
    LearningDriver,
    NormOptimalILC,
    TrialOutcome,
    certify,
    closed_loop_example,
    lifted_matrix,
)
from softarm.ilc.broyden import BroydenSettings, LiftedModelUpdate, causal_secant_step

SIGMA = np.radians(0.05)  # non-repetitive σ of the synthetic trials [rad]
R = smooth_reference()
P0 = lifted_matrix(closed_loop_example(20.0), N)  # the model
PT = lifted_matrix(closed_loop_example(20.0, T=0.06), N)  # the arm: 3x slower torque lag
W = ILCWeights.create(N, DT, 1.0, 0.05, 0.0)


def _learn(update: LiftedModelUpdate | None, iters: int = 12) -> tuple[list[float], list[dict]]:
    """RMS error [deg] per trial of the serial loop on PT with noise; the Broyden notes."""
    rng = np.random.default_rng(1)
    u, rms, notes = np.zeros(N), [], []
    for _ in range(iters):
        e = R[1:] - serial_output(PT, R, u) + SIGMA * rng.standard_normal(N)
        rms.append(float(np.degrees(np.sqrt(np.mean(e**2)))))
        solver = NormOptimalILC(P0, W)
        if update is not None:
            notes.append(update.observe({"a": u}, {"a": e}, {"a": np.ones(N, bool)}, {"a": W}))
            solver = update.solver("a", W)
        u = solver.update(u, e)
    return rms, notes


def _broyden(plants=None, **kw) -> LiftedModelUpdate:
    cert = {"nominal": P0, "slow": PT} if plants is None else plants
    return LiftedModelUpdate({"a": P0}, BroydenSettings(noise_rad=SIGMA, **kw), {"a": cert})


def test_secant_row_wise_and_causal():
    rng = np.random.default_rng(0)
    P = np.tril(rng.standard_normal((20, 20)))
    du, r = rng.standard_normal(20), rng.standard_normal(20)
    dP = causal_secant_step(P, du, r, damping=1.0, row_floor=1e-6)
    assert np.all(np.triu(dP, 1) == 0.0)  # stays lower-triangular (causal)
    np.testing.assert_allclose(dP @ du, r, rtol=1e-12, atol=1e-12)  # the secant, every row
    half = causal_secant_step(P, du, r, damping=0.5, row_floor=1e-6)
    np.testing.assert_allclose(half @ du, 0.5 * r, rtol=1e-12, atol=1e-12)
    # a row whose causal past saw little change gets at most r_i / μ of the step's size
    du[:5] = 1e-9
    dP = causal_secant_step(P, du, r, damping=1.0, row_floor=0.1)
    assert np.all(np.abs(dP[:5] @ du) <= np.abs(r[:5]) * 1e-9 * 5 / (0.1 * du @ du) + 1e-15)


def test_converges_where_the_plain_update_lags():
    plain, _ = _learn(None)
    quasi, notes = _learn(_broyden())
    floor = np.degrees(SIGMA)  # 0.05°: RMS of the noise alone
    # same first trials (no pair yet, then one), then the corrected model pulls ahead
    assert quasi[:2] == plain[:2]
    # bounds from 12 noise seeds: quasi/plain 0.565-0.59 at trial 5 and 0.47-0.52 at trial 8,
    # the last trial 1.19-1.46 x the noise floor, plain at trial 8 3.8-4.3 x the floor
    assert quasi[5] < 0.65 * plain[5]  # 0.29° against 0.49° (seed 1)
    assert quasi[8] < 0.6 * plain[8]  # 0.10° against 0.20°
    assert plain[8] > 3.0 * floor
    assert quasi[-1] < 1.6 * floor
    applied = [n["a"]["applied"] for n in notes[1:]]
    assert all(applied[:5])
    # near the floor the steps are within the noise: the gate stops the updates
    assert not any(applied[-4:])
    assert all(n["a"]["reason"] == "below the noise gate" for n in notes[-4:])
    assert all(n["a"]["snr"] < 3.0 for n in notes[-4:])


def test_gate_ignores_repeats_and_small_steps():
    upd = _broyden()
    rng = np.random.default_rng(2)
    u = np.radians(5.0) * np.sin(np.linspace(0, 3, N))
    ones = {"a": np.ones(N, bool)}
    for du in (0.0, 1e-5):  # a repeat, then a step far below the noise
        e = R[1:] - serial_output(PT, R, u + du) + SIGMA * rng.standard_normal(N)
        note = upd.observe({"a": u + du}, {"a": e}, ones, {"a": W})
        if du:
            assert note["a"]["applied"] is False and note["a"]["snr"] < 0.01
    np.testing.assert_array_equal(upd.P["a"], P0)


def test_unusable_samples_do_not_correct_their_rows():
    upd = _broyden()
    keep = np.ones(N, bool)
    keep[40:50] = False
    u1 = np.radians(3.0) * np.sin(np.linspace(0, 60, N))  # 2.5 Hz: where the lag matters
    for u in (np.zeros(N), u1):
        e = np.where(keep, R[1:] - serial_output(PT, R, u), 0.0)
        note = upd.observe({"a": u}, {"a": e}, {"a": keep}, {"a": W})
    assert note["a"]["applied"]
    np.testing.assert_array_equal(upd.P["a"][40:50], P0[40:50])
    # elsewhere half the secant (γ = 0.5) is met: the corrected model predicts the step better
    r = (PT - P0) @ u1
    change = (upd.P["a"] - P0) @ u1
    np.testing.assert_allclose(change[60:], 0.5 * r[60:], rtol=1e-9, atol=1e-12)
    assert np.linalg.norm(r[60:]) > 0.1 * np.linalg.norm(P0 @ u1)


def test_uncertified_law_is_rejected():
    # a certified plant of the opposite sign: no corrected law converges on it
    upd = _broyden(plants={"flipped": -P0})
    _, notes = _learn(upd, iters=4)
    assert all(n["a"]["applied"] is False for n in notes[1:])
    assert all(n["a"]["reason"] == "law not certified" for n in notes[1:])
    assert all(n["a"]["rho_max_certified"] >= 1.0 for n in notes[1:])
    np.testing.assert_array_equal(upd.P["a"], P0)


def test_state_round_trip():
    upd = _broyden()
    _learn(upd, iters=5)
    again = _broyden()
    again.load(upd.state())
    np.testing.assert_allclose(again.P["a"], upd.P["a"], rtol=0, atol=1e-15)
    assert again.state() == upd.state()


def test_settings_are_validated():
    for bad in ({"noise_rad": 0.0}, {"noise_rad": 1e-3, "damping": 1.5},
                {"noise_rad": 1e-3, "row_floor": 0.0}):  # fmt: skip
        with pytest.raises(ValueError, match="BroydenSettings"):
            BroydenSettings(**bad)


def test_driver_learns_with_the_corrected_model_and_resumes(tmp_path):
    solver = NormOptimalILC(P0, W)
    Q, L = solver.learning_matrices()
    axes = {"a": AxisProblem(R[1:], solver)}
    rng = np.random.default_rng(3)

    def trial(u, index):
        return TrialOutcome({"a": serial_output(PT, R, u["a"]) + SIGMA * rng.standard_normal(N)})

    cert = certify(Q, L, {"slow": PT})
    full = LearningDriver(axes, trial, tmp_path / "full", DriverConfig(n_trials=8), cert,
                          lifted_model=_broyden())  # fmt: skip
    full.run()
    plain = LearningDriver(axes, trial, tmp_path / "plain", DriverConfig(n_trials=8), cert)
    plain.run()
    last = [d.state.history[-1]["axes"]["a"]["rms_deg"] for d in (full, plain)]
    assert last[0] < 0.6 * last[1]
    assert any(h.get("lifted_model", {}).get("a", {}).get("applied") for h in full.state.history)
    # a resumed driver rebuilds the same corrected model from the saved state
    upd = _broyden()
    LearningDriver(axes, trial, tmp_path / "full", DriverConfig(n_trials=8), cert, resume=True,
                   lifted_model=upd)  # fmt: skip
    np.testing.assert_allclose(upd.P["a"], full._lifted.P["a"], rtol=0, atol=1e-15)


def test_broyden_with_a_sparse_qp_solver_is_a_user_error(tmp_path):
    from softarm.config import Learning
    from softarm.tasks.lifted_model import lifted_model_update

    s = Learning(lifted_model_update="broyden", constraints=True, qp_solver="piqp")
    with pytest.raises(ValueError, match=r"learning\.qp_solver=workset"):
        lifted_model_update(None, None, N, s)
    assert lifted_model_update(None, None, N, Learning()) is None  # off: nothing built
