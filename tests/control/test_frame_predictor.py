"""Model prediction of the angle over a lost frame (softarm.control.predictor) in the tracking
policy: exact on the exact plant, no kick where the stale angle kicks, delays, coasting cap,
nothing changed on valid frames, and the learning's lost-frame guard fed the same angle."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from tests.control._control_standin import StandInModel

from softarm.backends.base import Command, Measurement
from softarm.backends.fake import FakeBackend
from softarm.control import trajectories as tr
from softarm.control.closed_loop import plant_with_delay
from softarm.control.predictor import FramePredictor, prediction_coefficients
from softarm.control.tuning import tuned_config
from softarm.ilc.dropout import lost_frame_inputs
from softarm.tasks.tracking import TrackingPolicy, run_tracking

DT = 0.02
MODEL = StandInModel()
N_PRE = 50  # run_tracking's 1 s pre-roll at 50 Hz
MID_CARRY = 20  # trajectory sample 20: the carry (0.1 s … 0.7 s) at its fastest


class Dropping:
    """A backend whose measurements for the given log rows are lost (``valid`` False, NaN);
    ``latency`` > 0 hands on each frame that many outer steps late (a whole-sample delay)."""

    def __init__(self, backend: FakeBackend, rows: set[int], latency: int = 0) -> None:
        self.b, self.rows, self.latency = backend, rows, latency
        self.clock = backend.clock
        self.i = 0
        self.queue: list[Measurement] = []

    def reset(self, sp: Any, settle_s: float = 2.0) -> Measurement:
        self.i = 0
        m = self.b.reset(sp, settle_s)
        self.queue = [m] * self.latency
        return m

    def step(self, c: Command) -> Measurement:
        self.queue.append(self.b.step(c))
        m = self.queue.pop(0)
        self.i += 1
        return (
            replace(m, valid=False, alpha_rad=math.nan, beta_rad=math.nan)
            if self.i in self.rows
            else m
        )

    def close(self) -> None:
        pass


def _run(rows: set[int], coast_s: float | None = None, latency: int = 0) -> Any:
    fb = replace(tuned_config(MODEL, 5.0), measurement_delay_s=latency * DT)
    fake = FakeBackend(
        MODEL.axis_params("alpha", 1.0), MODEL.axis_params("beta", 1.0), load_mass_kg=0.2,
        gravity_m_s2=9.81,
    )  # fmt: skip
    traj = tr.carry(load_kg=0.2, pbar_bar=1.0, dt_s=DT)
    orig = TrackingPolicy.__init__

    def init(self: TrackingPolicy, *a: Any, **k: Any) -> None:
        orig(self, *a, **k, max_coast_s=coast_s)

    TrackingPolicy.__init__ = init  # type: ignore[method-assign]
    try:
        return run_tracking(Dropping(fake, rows, latency), MODEL, fb, traj, settle_s=0.0)
    finally:
        TrackingPolicy.__init__ = orig  # type: ignore[method-assign]


@pytest.mark.parametrize("latency", [0, 1])
def test_dropped_frame_mid_move_gives_no_kick_where_the_stale_angle_kicks(latency: int) -> None:
    """One frame lost mid-carry (the arm moving ≈ 1.7° per sample): on the exact plant the
    prediction is the model's own recursion, so the command and the motion are those of the run
    without the loss (to rounding); the stale angle instead steps the error by the motion of
    one sample, which the derivative term turns into a kick of tens of mbar."""
    ref = _run(set(), latency=latency)
    k = N_PRE + MID_CARRY
    pred = _run({k}, latency=latency)
    stale = _run({k}, coast_s=0.0, latency=latency)
    y = ref.log.measured["alpha_rad"]
    assert math.degrees(abs(y[MID_CARRY + 1] - y[MID_CARRY])) > 1.0  # really mid-move
    fed = pred.log.info["fed_alpha_rad"][MID_CARRY]
    assert fed == pytest.approx(y[MID_CARRY], abs=1e-9)
    kick = {}
    for name, r in (("pred", pred), ("stale", stale)):
        kick[name] = max(
            float(np.max(np.abs(r.log.info[f"dp_{a}_bar"] - ref.log.info[f"dp_{a}_bar"])))
            for a in ("alpha", "beta")
        )
    assert kick["stale"] > 0.02
    # α is exact to rounding; β carries the fake plant's one mismatch with the model the policy
    # assumes: its gravity is a constant torque while the feedforward follows cos β_SP, so the
    # recursion's input misses Δ²(Δp_ff) ≈ (M/2 + m) g R0 (Δβ)² / η ≈ 1e-5 bar over the lift
    assert kick["pred"] < 1e-4
    moved = np.abs(stale.log.measured["alpha_rad"] - y)
    assert math.degrees(float(np.nanmax(moved))) > 0.5  # the stale kick moves the arm


def test_valid_frames_change_nothing() -> None:
    """Without a lost frame the run is bit-identical to the stale-hold policy's."""
    a, b = _run(set()), _run(set(), coast_s=0.0)
    for key in ("dp_alpha_bar", "dp_beta_bar", "fed_alpha_rad", "fed_beta_rad"):
        assert np.array_equal(a.log.info[key], b.log.info[key])


def test_recursion_reproduces_the_discretised_model_with_a_fractional_delay() -> None:
    """The differenced input–output recursion predicts every sample of the model (ZOH, 5 ms
    measurement latency by the modified z-transform) from its past, up to a constant offset of
    the output that it cancels."""
    fb = replace(tuned_config(MODEL, 5.0), measurement_delay_s=0.005)
    abar, bbar = prediction_coefficients(MODEL, fb, "beta", 1.1, 0.2)
    A, B, C = plant_with_delay(MODEL, "beta", 1.1, 0.2, DT, 0, 0.005)
    rng = np.random.default_rng(0)
    u = rng.normal(0.0, 0.3, 80)
    x = np.zeros(A.shape[0])
    y = np.empty(80)
    for k in range(80):
        y[k] = float(C[0] @ x) + 0.1  # + an offset the model does not know
        x = A @ x + B[:, 0] * u[k]
    n = abar.size
    for k in range(n, 80):
        pred = -abar @ y[k - 1 :: -1][:n] + bbar @ u[k - 1 :: -1][:n]
        assert pred == pytest.approx(y[k], abs=1e-9)


def test_coasting_is_capped() -> None:
    """The predictor bridges at most ``max_coast`` lost frames, then hands back None (the
    caller holds the last angle) until its history is full again."""
    fb = tuned_config(MODEL, 5.0)
    p = FramePredictor(MODEL, fb, max_coast=2)
    for k in range(p.n):
        assert p.angle((0.01 * k, 0.0), 1.0, 0.0) is not None
        p.record((0.0, 0.0))
    got = []
    for _ in range(3):
        got.append(p.angle(None, 1.0, 0.0))
        p.record((0.0, 0.0))
    assert got[0] is not None and got[1] is not None and got[2] is None
    assert p.angle((0.1, 0.0), 1.0, 0.0) == (0.1, 0.0)
    p.record((0.0, 0.0))
    assert p.angle(None, 1.0, 0.0) is None  # history restarted: too short to predict
    with pytest.raises(ValueError, match="max_coast"):
        FramePredictor(MODEL, fb, max_coast=-1)
    traj = tr.hold(0.2, 0.0, 0.0, 1.0, dt_s=DT)
    with pytest.raises(ValueError, match="max_coast_s"):
        TrackingPolicy(MODEL, fb, traj, max_coast_s=math.nan)


def test_lost_frame_guard_uses_the_fed_angle() -> None:
    """The learning's lost-frame guard predicts the kick from what the controller was fed: a
    fed angle on the line through the valid neighbours injects nothing; without the fed angles
    the stale hold is assumed (the error of one sample's motion)."""
    y = np.linspace(0.0, 1.0, 11)
    ok = np.ones(11, bool)
    ok[5] = False
    stale = lost_frame_inputs(np.where(ok, y, 0.0), ok)
    assert stale[0][6] == pytest.approx(0.1)  # -w = -(y_4 - ỹ_5)
    fed = lost_frame_inputs(np.where(ok, y, 0.0), ok, fed=y)
    assert np.allclose(fed[0], 0.0)
    half = lost_frame_inputs(np.where(ok, y, 0.0), ok, fed=np.where(ok, y, 0.45))
    assert half[0][6] == pytest.approx(0.05)
