"""Stepped sine on an arm with an unknown transport delay: the settling of every sine grows
with the running estimate of τ, and the prior fits have the delay removed."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
from tests.sysid.test_sysid_delay import J, _points
from tests.test_identify_experiment import FAST  # the small design (levels given here)

from softarm.backends.base import Command, Measurement
from softarm.backends.fake import FakeBackend
from softarm.experiments import stepped_sine as ss
from softarm.model.params import AxisParams, inertia
from softarm.simconfig import load_config
from softarm.sysid import lti

TRUTH = AxisParams(eta=2.0, T=0.02, d=0.05, k=2.0)  # resonance ≈ 2.9 Hz, ζ ≈ 0.23
DELAY_STEPS = 20  # 0.4 s at 50 Hz: longer than the 4 discarded periods above 10 Hz / 4 ≈ 2.5 Hz


class DelayedFake:
    """The linear arm behind a line that delivers each setpoint ``DELAY_STEPS`` periods late."""

    def __init__(self) -> None:
        self.inner = FakeBackend(TRUTH, TRUTH)
        self.clock = self.inner.clock
        self.line: deque[np.ndarray] = deque()

    def reset(self, setpoints_bar: np.ndarray, settle_s: float = 2.0) -> Measurement:
        self.line = deque([np.asarray(setpoints_bar, dtype=float)] * DELAY_STEPS)
        return self.inner.reset(setpoints_bar, settle_s)

    def step(self, command: Command) -> Measurement:
        self.line.append(np.asarray(command.p_sp_bar, dtype=float))
        return self.inner.step(Command(self.line.popleft()))

    def close(self) -> None:
        pass


@pytest.mark.parametrize("tau", [0.0, 0.3])
def test_delay_prior_from_points(tau: float) -> None:
    pts = _points(tau, 0.01)
    tau_hat, prior = ss.delay_prior([pts["alpha"][1.0], pts["beta"][1.0]], J, 50.0)
    if tau == 0.0:
        assert (tau_hat, prior) == (0.0, 0.0)  # no delay: the settling is not lengthened
    else:
        assert tau_hat == pytest.approx(tau, abs=0.005)
        assert tau_hat < prior < tau + 0.02  # τ̂ + 2σ: a little more, never less


def test_unknown_delay_lengthens_the_settling_and_is_removed_from_the_prior() -> None:
    cfg = load_config(overrides=FAST)
    ident = cfg.experiments.identification
    assert ident.transport_delay_s is None  # τ unknown to the experiment
    rec = ss.run_stepped_sine(DelayedFake(), ident, cfg.arm, cfg.safety, [1.0])
    tau, fs = DELAY_STEPS / 50.0, 50.0
    n_meas = ident.n_periods - ident.n_discard_min
    jj = inertia(0.0, cfg.arm.link_mass_kg, cfg.arm.radius_m)
    for seg in rec.segments:  # the kept passes, designed after the first pilot
        n_p = round(fs / seg.freq_hz)
        n_settle = len(seg.t_s) // n_p - n_meas
        assert n_settle >= ident.n_discard_min + math.ceil(tau * seg.freq_hz - 1e-9)
        # and not absurd: the prior fit had the delay removed (else σ_min → 0 and the settling
        # asks for millions of periods); n_decay f/σ ≈ 5 f / 4.3 plus τ f
        assert n_settle <= ident.n_discard_min + math.ceil(
            5 * seg.freq_hz / 4.0 + tau * seg.freq_hz
        )
    for ax in ("alpha", "beta"):
        pts = rec.points[ax][1.0]
        f = np.array([p.freq_hz for p in pts])
        s = 2j * np.pi * f
        true = lti.frf(TRUTH, jj, s) * np.exp(-s * tau)
        g = np.array([p.G for p in pts])
        assert np.max(np.abs(g / true - 1)) < 0.01  # settled: the noise-free arm to 1 %
