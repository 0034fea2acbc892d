"""Same seed => identical signals; batch arm i == single backend trial i."""

from __future__ import annotations

import numpy as np

from softarm.backends.base import Command
from softarm.bench import _setpoint_schedule
from softarm.experiments.lissajous import run_lissajous
from softarm.sim.backend import SimBackend, SimBatch
from softarm.simconfig import SimConfig
from softarm.twin import layout as Ly


def _short(cfg: SimConfig) -> SimConfig:
    spec = cfg.experiments.lissajous.model_copy(update={"periods": 2, "settle_periods": 0})
    return cfg.model_copy(
        update={"experiments": cfg.experiments.model_copy(update={"lissajous": spec})}
    )


def test_same_seed_identical_signals(cfg: SimConfig) -> None:
    c = _short(cfg)
    runs = [run_lissajous(SimBackend(c, seed=s), c.experiments.lissajous)[0] for s in (7, 7, 8)]
    for key in ("alpha_rad", "beta_rad", "p_bar", "valid"):
        np.testing.assert_array_equal(runs[0].measured[key], runs[1].measured[key])
    assert not np.array_equal(runs[0].measured["alpha_rad"], runs[2].measured["alpha_rad"])


def test_batch_equals_single_trials(cfg: SimConfig) -> None:
    """Batch arm i is single trial i: the batch's SIMD lanes (softarm.twin.lanes_run) compute
    the same arithmetic with a vectorisable sine, cosine and logarithm (within one ulp of
    libm's), so the signals agree to 1e-9 relative rather than bit for bit."""
    n, steps = 3, 60
    sched = _setpoint_schedule(cfg, steps, 2)
    batch = SimBatch(cfg, n, seed=11)
    batch.reset(sched[0], settle_s=0.2)
    for k in range(steps):
        batch.step(np.tile(sched[k], (n, 1)), np.zeros(n))
    for i in range(n):
        sim = SimBackend(cfg, seed=11)
        sim.reset(sched[0], settle_s=0.2, trial=i)
        for k in range(steps):
            m = sim.step(Command(sched[k]))
        np.testing.assert_allclose(batch.meas[i, Ly.M_ALPHA], m.alpha_rad, rtol=1e-9)
        np.testing.assert_allclose(batch.meas[i, Ly.M_P : Ly.M_P + 3], m.p_bar, rtol=1e-9)


def test_schedule_run_equals_stepping(cfg: SimConfig) -> None:
    """The one-call open-loop schedule gives exactly the signals of stepping the batch."""
    n, steps = 3, 40
    sched = _setpoint_schedule(cfg, steps, 4)
    a = SimBatch(cfg, n, seed=5)
    a.reset(sched[0], settle_s=0.2)
    for k in range(steps):
        a.step(np.tile(sched[k], (n, 1)), np.zeros(n))
    b = SimBatch(cfg, n, seed=5)
    b.reset(sched[0], settle_s=0.2)
    meas, _ = b.run_schedule(np.repeat(sched[:, None, :], n, axis=1))
    np.testing.assert_array_equal(meas[-1], a.meas)
    assert meas.shape == (steps, n, Ly.NM)
