"""Link faults as rows of a matrix: each ends in its documented reaction within its stated time,
with the peak chamber pressure never above the limit plus margin (SAFETY.md, R6).

Each row is a 1 s real-time hold run over loopback against a board serving in a thread. The
fault starts at board time ``AT_S``; times are compared on the stack's clock (both restart at
the reset, within the transit time). Time limits carry 0.05 s of slack for a loaded host.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from softarm.sim.linkfaults import LinkFaults
from tests.net_support import served_board, stop_time, supervised_run

AT_S = 0.4
STEPS = 50
SLACK_S = 0.05


@dataclass(frozen=True)
class Row:
    """A link fault, its expected reaction and the time limit of the reaction [s]."""

    name: str
    faults: LinkFaults
    reaction: str  # "runs" (counted, maybe degraded) or "stop" (protective stop, vent ramp)
    limit_s: float = 0.0
    overrides: tuple[str, ...] = ()
    counted: tuple[str, ...] = field(default=())


ROWS = [
    Row("20 % packet loss", LinkFaults(loss=0.2, seed=3), "runs", counted=("loss_out", "loss_in")),
    Row("duplicated packets", LinkFaults(duplicate=0.3, seed=4), "runs", counted=("duplicate",)),
    Row("reordered packets", LinkFaults(reorder=0.3, seed=5), "runs", counted=("reorder",)),
    Row(
        "delay spikes of 50 ms",
        LinkFaults(spike_probability=0.05, spike_s=0.05, seed=6),
        "runs",
        counted=("spike",),
    ),
    # silent board: board_timeout_s (0.1) + one step
    Row("board stalls for 200 ms", LinkFaults(stall_at_s=AT_S, stall_s=0.2), "stop", 0.12),
    Row("board crashes", LinkFaults(crash_at_s=AT_S), "stop", 0.12),
    # frames stop or freeze: the supervisor's hold time (0.15) + one step
    Row("capture stream silent", LinkFaults(mocap_silent_at_s=AT_S), "stop", 0.17),
    Row(
        "capture stream frozen",
        LinkFaults(),
        "stop",
        0.17,
        overrides=(f"twin.faults=[{{kind: mocap_freeze, start_s: {AT_S}}}]",),
    ),
]


@pytest.mark.parametrize("row", ROWS, ids=[r.name for r in ROWS])
def test_link_fault_ends_in_its_reaction(row: Row) -> None:
    with served_board(row.faults, list(row.overrides)) as s:
        log, backend = supervised_run(s.cfg, STEPS)
        peak = s.board.stats.peak_pressure_bar
        injected = dict(s.board.shaper.injected)
        limit = s.cfg.safety.max_pressure_bar + s.cfg.safety.trip_margin_bar
    assert peak <= limit
    assert log.measured["p_bar"].max() <= limit
    t = stop_time(log)
    if row.reaction == "runs":
        assert t is None, log.events
        assert all(injected.get(k, 0) > 0 for k in row.counted), injected
        if row.name.startswith(("duplicated", "reordered", "delay")):
            assert backend.counter.counts.get("stale", 0) > 0  # older/doubled ones dropped
    else:
        assert t is not None, log.events
        assert AT_S - SLACK_S <= t <= AT_S + row.limit_s + SLACK_S, (t, log.events)
        # the stop path vents: the setpoints ramp to zero within the supervisor's vent time
        sp = log.command["p_sp_bar"]
        after = log.time_s >= t + 0.2 + 0.021
        assert after.any() and sp[after].max() == 0.0
