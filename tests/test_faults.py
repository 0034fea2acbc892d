"""Fault injection in the simulated backend: each fault does what it says, deterministically."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import yaml

from softarm.allocation import xi
from softarm.backends.base import Command
from softarm.config import ConfigError
from softarm.experiments import fault_matrix as fm
from softarm.sim.backend import SimBackend
from softarm.sim.fault_matrix import SimFaultCell
from softarm.simconfig import load_config
from softarm.twin.faults import FaultSpec
from tests.conftest import quiet_overrides

SP = np.array(xi(1.1, 0.2, 0.0)).reshape(3)


def _run(faults: str, steps: int = 50) -> tuple[SimBackend, list]:
    cfg = load_config(overrides=[*quiet_overrides(), f"twin.faults={faults}"])
    sim = SimBackend(cfg, seed=3)
    sim.reset(SP, settle_s=0.5)
    return sim, [sim.step(Command(SP)) for _ in range(steps)]


def test_dropout_window() -> None:
    _, ms = _run("[{kind: mocap_dropout, start_s: 0.2, duration_s: 0.1}]")
    valid = [m.valid for m in ms]
    # measurements at t = 0.02 k; the window covers t in [0.2, 0.3): steps 9..13 (t=0.2..0.28)
    assert valid[:9] == [True] * 9 and valid[9:14] == [False] * 5 and all(valid[14:])
    assert all(math.isnan(m.alpha_rad) for m in ms[9:14])


def test_freeze_repeats_frame_number() -> None:
    _, ms = _run("[{kind: mocap_freeze, start_s: 0.2, duration_s: 0.2}]")
    frames = [m.frame for m in ms]
    assert len(set(frames[9:19])) == 1 and frames[20] > frames[9]


def test_flip_and_bias() -> None:
    _, clean = _run("[]")
    _, flip = _run("[{kind: mocap_flip, start_s: 0.0}]")
    _, bias = _run("[{kind: mocap_bias, start_s: 0.0, value: 3.0}]")
    d_flip = np.array([f.alpha_rad - c.alpha_rad for f, c in zip(flip, clean, strict=True)])
    assert np.allclose(np.abs(d_flip), math.pi)
    d_bias = np.array([b.alpha_rad - c.alpha_rad for b, c in zip(bias, clean, strict=True)])
    assert np.allclose(d_bias, math.radians(3.0))


def test_latency_delivers_frames_late_and_pressures_fresh() -> None:
    _, clean = _run("[]")
    _, late = _run("[{kind: mocap_latency, start_s: 0.0, value: 2}]")
    for k in range(2, len(clean)):
        assert late[k].frame == clean[k - 2].frame
        assert late[k].capture_time_s == clean[k - 2].capture_time_s
        assert late[k].alpha_rad == clean[k - 2].alpha_rad
        assert late[k].beta_rad == clean[k - 2].beta_rad
        assert np.array_equal(late[k].p_bar, clean[k].p_bar)  # only the frame is late


def test_pressure_nan_is_rejected_by_the_valve_board() -> None:
    sim, ms = _run("[{kind: pressure_nan, channel: 1, start_s: 0.1, duration_s: 0.3}]")
    assert sim.rejected_pressure_samples == 300
    assert all(np.all(np.isfinite(m.p_bar)) for m in ms)
    assert abs(sim.truth.p_bar[1] - SP[1]) < 0.05  # the loop held the pressure meanwhile


def test_valve_saturation_and_trip() -> None:
    sim, ms = _run("[{kind: valve_saturation, channel: 0, value: 1.0, start_s: 0.1}]", 100)
    cfg = sim.cfg
    limit = cfg.safety.max_pressure_bar + cfg.safety.trip_margin_bar
    assert ms[-1].tripped  # stuck-open valve: the board vented on over-pressure
    # the board trips at max + margin/2; the spool closes within a few ms of full flow
    # (~0.03 bar/ms), so the peak stays below max + margin
    assert sim.max_pressure_bar < limit


def test_setpoint_scale_is_clamped_to_the_maximum() -> None:
    sim, ms = _run("[{kind: setpoint_scale, value: 2.0, start_s: 0.0}]", 100)
    cfg = sim.cfg
    assert max(float(m.p_bar.max()) for m in ms) <= cfg.safety.max_pressure_bar + 0.05


def test_leak_lowers_pressure_against_command() -> None:
    sim, _ = _run("[{kind: leak, channel: 2, value: 0.2}]", 50)
    clean, _ = _run("[]", 50)
    # the PID compensates most of it but the leak costs steady valve opening; the pressure
    # error stays small and the valve command differs
    assert abs(sim.truth.p_bar[2] - clean.truth.p_bar[2]) < 0.05
    assert sim.x[11] > clean.x[11] + 0.01  # spool C held further open toward supply


def test_heavier_object_scales_mounted_load() -> None:
    cfg = load_config(
        overrides=[*quiet_overrides(), "twin.faults=[{kind: heavier_object, value: 2}]"]
    )
    sim = SimBackend(cfg)
    sim.mount_load(0.2)
    sim.reset(SP, settle_s=0.1)
    assert sim.truth.load_kg == pytest.approx(0.4)


def test_bad_fault_specs_refused() -> None:
    with pytest.raises(ConfigError, match="valve_saturation"):
        load_config(overrides=["twin.faults=[{kind: valve_saturation, value: 3}]"])
    with pytest.raises(ConfigError, match="kind"):
        load_config(overrides=["twin.faults=[{kind: meteor}]"])
    # a leak is packed into the arm at the reset: a window would be silently ignored
    with pytest.raises(ConfigError, match="whole trial"):
        load_config(overrides=["twin.faults=[{kind: leak, value: 1, start_s: 0.5}]"])


def test_random_dropouts_are_seeded() -> None:
    a = [m.valid for m in _run("[{kind: mocap_dropout, probability: 0.3}]")[1]]
    b = [m.valid for m in _run("[{kind: mocap_dropout, probability: 0.3}]")[1]]
    assert a == b and 5 < a.count(False) < 30


# --- the fault matrix as data -------------------------------------------------------------------


def _table_row(name: str) -> fm.FaultRow:
    return next(r for r in fm.FAULT_TABLE if r.name == name)


def test_every_table_row_is_complete_and_named_once_per_target() -> None:
    keys = [(r.name, r.target) for r in fm.FAULT_TABLE]
    assert len(keys) == len(set(keys)) == 16
    for r in fm.FAULT_TABLE:
        assert r.expected and r.limit_s > 0
        # every row injects something, except the false-alarm row and the process row
        injects = r.twin_faults != "[]" or r.stack_fault is not None
        assert injects or r.name == "no fault (false alarms)" or r.kind == "process"
        for spec in yaml.safe_load(r.twin_faults) or []:
            FaultSpec.model_validate(spec)  # a valid twin.faults entry


def test_run_row_reports_the_reaction_and_its_time() -> None:
    cfg = load_config()
    row = fm.run_row(_table_row("gap longer than the hold time"), SimFaultCell(cfg), cfg)
    assert row.handled and row.target == "motion capture"
    # the stop comes once frames are missing for the hold time (0.15 s), counted from the last
    # good measurement (one outer step, 0.02 s, before the onset), within one outer step
    t = row.time_to_reaction_s
    assert t is not None and 0.15 - 0.02 - 1e-9 <= t <= 0.15 + 0.02
    assert row.max_pressure_bar < cfg.safety.max_pressure_bar and row.non_finite_commands == 0
    # a leak is there from the reset: it is timed from the start of the run, never negative
    leak = fm.run_row(_table_row("leak"), SimFaultCell(cfg), cfg)
    assert leak.handled and leak.time_to_reaction_s is not None
    assert 0.0 <= leak.time_to_reaction_s < _table_row("leak").limit_s


def test_a_check_fails_when_the_fault_is_not_handled() -> None:
    """The checks are not vacuous: a leak check on an arm without a leak, and the stop check
    of the stuck valve on an arm without the fault, both fail."""
    cfg = load_config()
    cell = SimFaultCell(cfg)
    for name in ("leak", "valve saturation (stuck open)"):
        row = replace(_table_row(name), twin_faults="[]")
        out = fm.run_row(row, cell, cfg)
        assert not out.handled and out.time_to_reaction_s is None, out


def test_stream_row_needs_no_arm_and_task_rows_need_a_model() -> None:
    cfg = load_config()
    row = fm.run_row(_table_row("angle past the range"), SimFaultCell(cfg), cfg)
    assert row.handled and row.time_to_reaction_s == 0.0 and row.max_angle_deg == 81.0
    with pytest.raises(ValueError, match="needs a model"):
        fm.run_row(_table_row("missed pick"), SimFaultCell(cfg), cfg)
    kinds = [r.kind for r in fm.FAULT_TABLE]
    table = [r for r in fm.FAULT_TABLE if r.kind in ("stream", "task")]
    assert kinds.count("task") == 2
    assert [r.fault for r in fm.run_table(SimFaultCell(cfg), cfg, table=table)] == [
        "angle past the range"
    ]


def test_the_matrix_runner_does_not_load_the_twin() -> None:
    code = (
        "import sys, softarm.experiments.fault_matrix\n"
        "bad = [m for m in sys.modules if m.startswith(('softarm.twin', 'softarm.sim.backend'))]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
