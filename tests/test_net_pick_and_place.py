"""Pick-and-place over the link in real time, short (slow): the whole application with a given
model and correction, one joint-learning iteration and 3 trials against a virtual valve board
serving in a thread, beside the same run in simulated time for seeds 0-2.

The full-size comparison (a correction learnt beforehand, 3 joint iterations, 20 trials, 5 seeds)
is ``benchmarks/net_pick_and_place.py`` with its committed JSON. Here the correction starts at
zero (learning one first would take minutes). Without a correction the cycle grazes the tray:
in simulated time every trial of seeds 0-2 is judged ``tray_collision``, a knife-edge verdict
that the link's millisecond timing flipped to success in 2 of 5 trials in one run, so the
verdicts are only checked for being there; the success comparison is the benchmark's, with a
learnt correction (20/20 on both sides). What is compared here is what the stack measured.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from softarm import pipeline
from softarm.backends.net import NetCell
from softarm.results import read_manifest
from softarm.sim.cell import TwinCell
from softarm.sim.served import served_board
from softarm.simconfig import load_config

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime

SHORT = [
    "experiments.lissajous.periods=2", "experiments.lissajous.settle_periods=0",
    "pick_and_place.iteration0_trials=0", "net.rt_priority=10",
]  # fmt: skip
TRIALS, ITERATIONS = 3, 1
AXES = ("alpha", "beta")


def _run(cfg: Any, cell: Any, out: Path, model: Any, seed: int) -> tuple[dict, list[dict]]:
    zero = {a: np.zeros(pipeline.build_cycle(cfg, model).trajectory.n_samples) for a in AXES}
    m = pipeline.pick_and_place(
        cfg, cell, out, trials=TRIALS, iterations=ITERATIONS, model=model, initial=zero,
        seed=seed, echo=lambda _: None,
    )  # fmt: skip
    recs = read_manifest(out / "joint" / "iterations.jsonl") + read_manifest(
        out / "trials" / "manifest.jsonl"
    )
    return m, recs


def _mean_rms(recs: list[dict]) -> dict[str, float]:
    return {a: float(np.mean([r["rms_error_deg"][a] for r in recs])) for a in AXES}


@pytest.mark.slow
def test_pick_and_place_over_the_link_matches_the_in_process_run(tmp_path: Path) -> None:
    cfg = load_config(overrides=SHORT)
    model = pipeline.identify(cfg.stack(), TwinCell(cfg, seed=0)).value
    local = {s: _run(cfg.stack(), TwinCell(cfg, s), tmp_path / f"l{s}", model, s) for s in range(3)}
    with served_board(cfg, seed=0) as srv:
        stack = srv.cfg.stack()
        m, recs = _run(stack, NetCell.from_config(stack), tmp_path / "net", model, 0)
        srv.board.score_trial()
        scores = {s["trial"]: s for s in srv.board.stats.scores}
    rt = m["realtime"]
    assert rt["steps"] > 0 and rt["deadline_miss_fraction"] < 0.01
    assert len(recs) == TRIALS + ITERATIONS + 1
    # every cycle over the link ran to its end: no trip, no protective stop, valid frames
    assert not any(r["tripped"] for r in recs)
    assert all(r["measured"]["frames_valid"] > 0.95 for r in recs)
    # the board judged every object trial (the twin's verdict, never sent to the stack)
    assert sorted(scores) == sorted(r["index"] for r in recs)
    assert all(s["cause"] or s["success"] for s in scores.values())  # a verdict with a cause
    # the cycle's tracking error: the link run differs from the same seed in simulated time by
    # no more than the seeds differ among themselves
    rms = {s: _mean_rms(lr) for s, (_, lr) in local.items()}
    net = _mean_rms(recs)
    for a in AXES:
        vals = [rms[s][a] for s in rms]
        assert abs(net[a] - rms[0][a]) <= max(vals) - min(vals), (a, net, rms)
