"""Supervisor behaviours (reliability R2, R4, R5, R7) on the simulated arm with injected faults."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.allocation import xi
from softarm.backends.base import Command, Measurement
from softarm.runner import run, sim_observer
from softarm.sim.backend import SimBackend
from softarm.simconfig import load_config
from softarm.supervisor import State, Supervisor, SupervisorConfig
from tests.conftest import quiet_overrides

SP = np.array(xi(1.1, 0.2, 0.1)).reshape(3)


class Hold:
    """Constant setpoints; records what it saw."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.seen: list[Measurement] = []
        self.fail_at = fail_at

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        if step == self.fail_at:
            raise RuntimeError("controller bug")
        self.seen.append(meas)
        return Command(SP.copy()), {}


def _go(faults: str, steps: int = 60, policy: Hold | None = None):
    cfg = load_config(overrides=[*quiet_overrides(), f"twin.faults={faults}"])
    sim = SimBackend(cfg, seed=1)
    sup = Supervisor(SupervisorConfig(max_pressure_bar=cfg.safety.max_pressure_bar))
    pol = policy or Hold()
    log = run(sim, pol, steps, SP, settle_s=0.5, observer=sim_observer(sim), supervisor=sup)
    return sim, sup, pol, log


def test_one_dropped_frame_changes_nothing() -> None:
    _, sup, _pol, log = _go("[{kind: mocap_dropout, start_s: 0.2, duration_s: 0.02}]")
    assert sup.state is State.RUNNING and sup.counts == {"missing": 1}
    assert not log.events
    np.testing.assert_array_equal(log.command["p_sp_bar"], np.tile(SP, (60, 1)))


def test_short_gap_degrades_then_recovers() -> None:
    _, _sup, _, log = _go("[{kind: mocap_dropout, start_s: 0.2, duration_s: 0.1}]")
    kinds = [e["kind"] for e in log.events]
    assert kinds == ["degraded", "recovered"]
    state = log.info["supervisor_state"]
    assert state.max() == 1.0 and state[-1] == 0.0


def test_long_gap_is_a_protective_stop_that_vents() -> None:
    sim, sup, _, log = _go("[{kind: mocap_dropout, start_s: 0.2, duration_s: 1.0}]")
    assert sup.state is State.STOPPED and "motion capture lost" in sup.stop_reason
    stop_t = next(e["time_s"] for e in log.events if e["kind"] == "protective_stop")
    # the last good frame was captured at 0.175 s (measurement at 0.18 s, 5 ms latency); the
    # stop comes at the first outer step whose gap exceeds the 0.15 s hold time: t = 0.34 s
    assert stop_t == pytest.approx(0.34)
    sp = log.command["p_sp_bar"]
    k_vent = round((stop_t + 0.2) / 0.02)
    assert np.all(sp[k_vent:] == 0.0)  # vented within the ramp time
    assert sim.truth.p_bar.max() < 0.3  # and the chambers are emptying


def test_frozen_frames_are_stale() -> None:
    _, sup, _, _ = _go("[{kind: mocap_freeze, start_s: 0.2, duration_s: 0.06}]")
    assert sup.counts.get("stale", 0) == 3


def test_nan_frames_rejected_and_commands_finite() -> None:
    _, sup, pol, log = _go("[{kind: mocap_nan, start_s: 0.2, duration_s: 0.04}]")
    assert sup.counts.get("non_finite") == 2
    assert all(not m.valid for m in pol.seen[10:12])
    assert np.all(np.isfinite(log.command["p_sp_bar"]))


def test_flip_is_rejected_as_a_jump_then_stops() -> None:
    _, sup, _, _log = _go("[{kind: mocap_flip, start_s: 0.2}]")
    assert sup.counts.get("jump", 0) >= 1
    assert sup.state is State.STOPPED  # the flipped stream never becomes acceptable


def test_angle_past_limit_stops_in_one_step() -> None:
    # a bias that puts α beyond 75 + 5 degrees: accepted as a frame? no: it jumps -> rejected;
    # build the bias slowly instead via a direct check of observe()
    sup = Supervisor()
    m = Measurement(
        tick=20,
        time_s=0.02,
        frame=4,
        capture_time_s=0.015,
        alpha_rad=1.45,
        beta_rad=0.0,
        valid=True,
    )
    sup.observe(m)
    assert sup.state is State.STOPPED and "angle beyond" in sup.stop_reason


def test_exception_in_controller_runs_the_stop_sequence() -> None:
    cfg = load_config(overrides=quiet_overrides())
    sim = SimBackend(cfg, seed=1)
    sup = Supervisor()
    with pytest.raises(RuntimeError, match="controller bug"):
        run(sim, Hold(fail_at=20), 60, SP, settle_s=0.5, supervisor=sup)
    assert sup.state is State.STOPPED and "controller bug" in sup.stop_reason
    assert sim.truth.p_bar.max() < SP.max()  # venting started


def test_wrong_gain_is_clamped_and_the_board_trips_below_limit_plus_margin() -> None:
    sim, _sup, _, _log = _go("[{kind: setpoint_scale, value: 2.5}]", steps=80)
    cfg = sim.cfg
    assert sim.max_pressure_bar <= cfg.safety.max_pressure_bar + cfg.safety.trip_margin_bar


def test_bad_config_refused() -> None:
    with pytest.raises(ValueError, match=r"supervisor\.hold_time_s"):
        SupervisorConfig(hold_time_s=0.001)
