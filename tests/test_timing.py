"""The timing contract: integer ticks, dividing rates, sampling order, latency."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.backends.base import Command
from softarm.backends.fake import FakeBackend
from softarm.config import load_stack_config
from softarm.control.trajectories import TrajectoryError
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.model.params import AxisParams
from softarm.sim.backend import SimBackend
from softarm.simconfig import SimConfig, load_config
from softarm.tasks import cycle as cy
from softarm.tasks import learning as lt
from softarm.tasks import track_experiment as te
from softarm.tasks.tracking import run_tracking
from softarm.timing import Clock, divides
from tests.conftest import quiet_overrides


def test_clock_ratio_and_exact_time() -> None:
    c = Clock(1000, 50)
    assert c.ratio == 20
    assert c.outer_tick(7) == 140
    # time from the integer tick is exact, never accumulated
    assert c.tick_time(10**9 + 1) == (10**9 + 1) / 1000
    acc = 0.0
    for _ in range(10**5):
        acc += c.inner_dt
    assert acc != c.tick_time(10**5)  # accumulating drifts; the clock does not
    assert c.tick_time(10**5) == 100.0


@pytest.mark.parametrize(("inner", "outer"), [(1000, 30), (1000, 0), (100, 200)])
def test_rates_that_do_not_divide_are_refused(inner: int, outer: int) -> None:
    with pytest.raises(ValueError, match="outer_rate_hz"):
        Clock(inner, outer)


def test_divides_names_the_field() -> None:
    assert divides(200, 1000, "twin.mocap.rate_hz") == 5
    with pytest.raises(ValueError, match=r"twin\.mocap\.rate_hz=300"):
        divides(300, 1000, "twin.mocap.rate_hz")


def test_setpoint_applies_from_the_outer_tick(quiet_cfg: SimConfig) -> None:
    """Step n's setpoints are used by the PID from tick 20 n on, for exactly 20 ticks."""
    sim = SimBackend(quiet_cfg, record_ticks=True)
    sim.reset(np.array([1.0, 1.0, 1.0]), settle_s=0.2)
    sim.step(Command(np.array([1.0, 1.0, 1.0])))
    sim.step(Command(np.array([1.3, 1.0, 1.0])))
    log = np.concatenate(sim.tick_log)
    sp_a = log[:, 0]
    assert np.all(sp_a[:20] == 1.0) and np.all(sp_a[20:40] == 1.3)
    # the pressure responds only after the setpoint changed (causality at the tick boundary)
    assert np.all(np.abs(log[:20, 6] - 1.0) < 0.01)
    assert log[25, 6] > 1.01


def test_motion_capture_latency_and_rate() -> None:
    cfg = load_config(overrides=[*quiet_overrides(), "twin.mocap.latency_ms=7"])
    sim = SimBackend(cfg)
    m = sim.reset(np.array([1.0, 1.0, 1.0]), settle_s=0.2)
    every = cfg.timing.inner_rate_hz // cfg.twin.mocap.rate_hz
    for _ in range(10):
        m = sim.step(Command(np.array([1.0, 1.0, 1.0])))
        age_ticks = m.tick - round(m.capture_time_s * cfg.timing.inner_rate_hz)
        # newest frame available: captured at least 7 ticks ago, and less than 7 + one frame
        assert 7 <= age_ticks < 7 + every


def test_mocap_rate_must_divide_inner_rate() -> None:
    from softarm.config import ConfigError

    with pytest.raises(ConfigError, match=r"twin\.mocap\.rate_hz"):
        load_config(overrides=["twin.mocap.rate_hz=300"])


def _sheet_model() -> LPVModel:
    """A constant-parameter model sheet (what the trajectory builders and the fake need)."""
    ax = AxisModel(
        eta=ParamPolynomial((8.5,)),
        T=ParamPolynomial((0.01,)),
        d=ParamPolynomial((0.1,)),
        k=ParamPolynomial((1.0,)),
    )
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax, gravity_m_s2=0.0)


def test_one_clock_moves_last_the_same_seconds_at_any_outer_rate() -> None:
    """Every trajectory samples at timing.outer_rate_hz: at 100 Hz a carry has twice the
    samples of 50 Hz and lasts the same seconds, and so does the whole cycle."""
    model, runs = _sheet_model(), {}
    for rate in (50, 100):
        stack = load_stack_config(overrides=[f"timing.outer_rate_hz={rate}"])
        traj, _ = lt.task_trajectory("carry", model, stack)
        move = traj.phase("carry")
        cycle = cy.build_cycle(stack.pick_and_place, 0.2, (1.0, 1.2), dt_s=stack.timing.outer_dt_s)
        ct = cycle.trajectory
        runs[rate] = (traj.dt_s, move.stop - move.start, (traj.n_samples - 1) * traj.dt_s, ct)
    assert runs[50][0] == 0.02 and runs[100][0] == 0.01
    assert runs[100][1] == 2 * runs[50][1] == 60  # 0.6 s of carry at both rates
    assert runs[100][2] == pytest.approx(runs[50][2])
    c50, c100 = runs[50][3], runs[100][3]
    assert (c100.n_samples - 1) * 0.01 == pytest.approx((c50.n_samples - 1) * 0.02) == 2.78
    for name in ("carry", "eject", "return"):
        # a phase begins at the pose of its sample start − 1
        t50, t100 = (c50.phase(name).start - 1) * 0.02, (c100.phase(name).start - 1) * 0.01
        assert t100 == pytest.approx(t50)


def test_a_trajectory_at_another_rate_than_the_backend_is_refused() -> None:
    """A 50 Hz trajectory (or controller) on a 100 Hz backend is refused when the trial is
    built, naming both periods; matching rates run."""
    model = _sheet_model()
    s50 = load_stack_config()
    s100 = load_stack_config(overrides=["timing.outer_rate_hz=100"])
    traj50, _ = lt.task_trajectory("return", model, s50)
    traj100, _ = lt.task_trajectory("return", model, s100)
    fb50, fb100 = te.feedback_config(s50, model), te.feedback_config(s100, model)
    p = AxisParams(eta=8.5, T=0.01, d=0.1, k=1.0)
    fake = FakeBackend(p, p, clock=Clock(1000, 100))
    kw = {"settle_s": 0.0, "p_max_bar": 3.0}
    with pytest.raises(TrajectoryError, match=r"trajectory sample time 0\.02 s .* 0\.01 s"):
        lt.TrackingTrial(fake, model, fb100, traj50, **kw)
    with pytest.raises(TrajectoryError, match=r"controller \(feedback\.dt_s\) sample time 0\.02"):
        lt.TrackingTrial(fake, model, fb50, traj100, **kw)
    with pytest.raises(TrajectoryError, match="outer period"):
        run_tracking(fake, model, fb100, traj50, settle_s=0.0, preroll_s=0.0)
    out = lt.TrackingTrial(fake, model, fb100, traj100, **kw)({}, 0)
    assert out.valid and np.all(np.isfinite(np.asarray(out.outputs["alpha"])))
