"""Per-step link timing (``info/link_*``): the recorder, a real-time run over the link, and the
trial signals files that carry it."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from softarm.backends.net_steps import COLUMNS, LinkSteps
from softarm.runner import RunLog
from softarm.tasks.cycle_trial import run_trials
from tests.net_support import served_board, supervised_run

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime


def test_recorder_rows_frames_held_acks_and_growth() -> None:
    s = LinkSteps(capacity=2)
    s.start(first_seq=10)
    frames = [0, 4, 4, 9]  # step 2 holds step 1's frame; step 3 skipped one
    for n, fr in enumerate(frames):
        s.frames_rx, s.states_rx = (0, 0) if n == 2 else (4, 4)
        s.observed(20 * n, 0.001, fr, 0.004, vent=False)
        s.sent(10 + n, 0.02 * n + 0.0017, 0.02 * n)
    s.acknowledged(10, 5, 0.0025)
    s.acknowledged(12, 50, 0.0423)  # step 2's setpoint applied one chunk late
    s.acknowledged(99, 0, 0.0)  # not of this run: ignored
    c = s.columns(5)
    assert set(c) == set(COLUMNS) and all(v.shape == (5,) for v in c.values())
    assert np.isnan(c["link_frame_advance"][0])
    assert list(c["link_frame_advance"][1:4]) == [4, 0, 5]
    assert list(c["link_frames_rx"][:4]) == [4, 4, 0, 4]
    assert np.allclose(c["link_send_s"][:4], 0.0017)
    assert c["link_ack_tick"][0] == 5 and c["link_ack_tick"][2] == 50
    assert np.isnan(c["link_ack_tick"][1]) and np.isnan(c["link_ack_tick"][3])
    assert math.isclose(c["link_ack_s"][0], 0.0025 - 0.0017)
    assert np.all(np.isnan(c["link_frame"][4:]))  # past the steps: NaN
    s.start(first_seq=20)
    assert s.n == 0 and np.all(np.isnan(s.columns(2)["link_frame"]))


def test_realtime_run_over_the_link_logs_its_per_step_link_timing() -> None:
    with served_board() as srv:
        log, _ = supervised_run(srv.cfg, 40)
    assert not log.stopped, log.events
    info, n = log.info, 40
    assert all(info[c].shape == (n,) for c in COLUMNS)
    # the columns describe what the policy saw: the same frames, their advance
    assert np.array_equal(info["link_frame"], log.measured["frame"])
    assert np.array_equal(info["link_frame_advance"][1:], np.diff(log.measured["frame"]))
    # a setpoint is applied only after it was sent: its acknowledging state is later than the
    # state the step read, by at least one board chunk
    ack, tick = info["link_ack_tick"], info["link_state_tick"]
    acked = np.isfinite(ack)
    assert acked.sum() >= n - 2
    assert np.all(ack[acked] > tick[acked])
    assert np.all(info["link_ack_s"][acked] > 0) and np.all(info["link_send_s"] > 0)
    assert np.all(info["link_vent"] == 0)


class _FakeTrial:
    """run(correction, index) → (outcome, record) with ``last_log`` set, as CycleTrial."""

    def __init__(self) -> None:
        self.last_log: RunLog | None = None

    def run(self, correction: Any, index: int) -> tuple[None, dict[str, Any]]:
        t = np.arange(5) * 0.02
        self.last_log = RunLog(
            time_s=t,
            measured={"alpha_rad": t + index},
            info={"link_frame": np.arange(5) * 4.0},
        )
        return None, {"index": index}


def test_trials_write_their_signals_when_asked(tmp_path: Path) -> None:
    manifest = tmp_path / "trials" / "manifest.jsonl"
    sig = tmp_path / "trials" / "signals"
    run_trials(_FakeTrial(), {}, 2, 100, manifest, signals_dir=sig)  # type: ignore[arg-type]
    assert sorted(p.name for p in sig.iterdir()) == ["trial_0000.h5", "trial_0001.h5"]
    with h5py.File(sig / "trial_0001.h5") as f:
        assert f.attrs["index"] == 101
        assert np.allclose(f["measured/alpha_rad"][()], np.arange(5) * 0.02 + 101)
        assert np.allclose(f["info/link_frame"][()], np.arange(5) * 4.0)
    assert [json.loads(x)["trial"] for x in manifest.read_text().splitlines()] == [0, 1]
    other = tmp_path / "none" / "manifest.jsonl"
    run_trials(_FakeTrial(), {}, 1, 0, other)  # type: ignore[arg-type]
    assert not (other.parent / "signals").exists()


class _RealTimeTrial(_FakeTrial):
    """A real-time trial (its log has a timing summary) that fails at trial ``fail_at``."""

    def __init__(self, fail_at: int = 99) -> None:
        super().__init__()
        self.fail_at = fail_at

    def run(self, correction: Any, index: int) -> tuple[None, dict[str, Any]]:
        if index == self.fail_at:
            raise KeyboardInterrupt
        out = super().run(correction, index)
        assert self.last_log is not None
        self.last_log.realtime = {"steps": 5}
        return out


def test_real_time_trials_write_their_signals_after_the_stage_and_on_any_exit(
    tmp_path: Path,
) -> None:
    sig = tmp_path / "signals"
    during: list[int] = []

    def seen(_: dict[str, Any]) -> None:
        during.append(len(list(sig.glob("*.h5"))) if sig.exists() else 0)

    run_trials(_RealTimeTrial(), {}, 3, 0, tmp_path / "m.jsonl", seen, sig)  # type: ignore[arg-type]
    assert during == [0, 0, 0]  # nothing written between trials (the board's heartbeat)
    assert len(list(sig.glob("*.h5"))) == 3
    sig2 = tmp_path / "signals2"
    try:
        run_trials(_RealTimeTrial(fail_at=2), {}, 4, 0, tmp_path / "m2.jsonl", None, sig2)  # type: ignore[arg-type]
    except KeyboardInterrupt:
        pass
    assert sorted(p.name for p in sig2.iterdir()) == ["trial_0000.h5", "trial_0001.h5"]


def test_step_by_step_comparison_names_the_link_timing_events() -> None:
    """benchmarks/link_step_by_step.py: which steps of a link trial had a timing event."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from link_step_by_step import timing_events

    n = 6
    s = {
        "alpha_rad": np.zeros(n),
        "link_state_tick": 20.0 * np.arange(n),
        "link_frame_advance": np.array([np.nan, 4, 4, 4, 4, 4]),
        "link_ack_tick": 20.0 * np.arange(n) + 5,
    }
    assert timing_events(s, (20, 4, 5, 1000))["steps"] == []
    s["link_state_tick"][2] -= 5  # the board a chunk late: step 2 read tick 35
    s["link_frame_advance"][2:4] = [3, 5]
    s["link_ack_tick"][4] = np.nan  # step 4's setpoint never applied (superseded)
    ev = timing_events(s, (20, 4, 5, 1000))
    assert ev["steps"] == [2, 3, 4]
    assert ev["state_not_of_its_tick"] == [2] and ev["setpoint_not_applied_at_its_tick"] == [4]
