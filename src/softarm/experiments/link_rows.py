"""The link faults as rows of the fault matrix (R6; control side: nothing here imports the twin).

Each row holds the pose of the ``hold`` rows in real time over loopback to a virtual valve board
(:func:`softarm.experiments.fault_matrix.run_row`, kind ``link``) with seeded link faults
injected by the board (:mod:`softarm.sim.linkfaults`), from board time ``AT_S`` where the fault
has an onset. The reactions and their stated bounds (docs/protocol.md, SAFETY.md):

* loss, duplication, reordering, delay spikes: the run goes on (no protective stop), the
  injected faults and the datagrams dropped as stale are counted;
* a silent board (stalled for 200 ms, or crashed): degraded (its frames stop), then a
  protective stop through the one stop path (setpoints ramped to 0) within
  ``net.board_timeout_s`` + 2 outer periods: the watchdog is read once per step, so the stop
  shows at the first step after the time-out (≤ 1 period), plus one period for the board's
  last chunk and the step's wake-up;
* a silent or frozen capture stream: degraded, then protective stop within the supervisor's
  ``hold_time_s`` + 2 outer periods (the same two contributions);
* a silent stack (it died): the board's heartbeat vent within ``net.heartbeat_timeout_s`` +
  1 outer period (the board checks once per chunk, which is shorter than a period), then the
  chambers exhaust.

In every row the peak chamber pressure must stay at or below ``safety.max_pressure_bar`` +
``safety.trip_margin_bar``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from softarm.experiments.fault_matrix import (
    BOARD_VENT,
    FAULT_TABLE,
    FaultRow,
    Observed,
    StackFault,
)
from softarm.supervisor import State

AT_S = 0.4
"""Onset of the timed link faults [s, board time since the reset]."""
VENTED_BAR = 0.5
"""True chamber pressure below which the arm counts as vented at the end of a row [bar]."""

Check = Callable[[Observed], tuple[bool, str]]


def _peak_ok(o: Observed) -> tuple[bool, str]:
    peak = o.board.max_pressure_bar
    return peak <= o.limit_bar, f"peak {peak:.2f} bar (limit + margin {o.limit_bar:.2f})"


def _stop_time(o: Observed) -> float | None:
    t = o.event_time("protective_stop")
    return None if t is None else t - AT_S


def _ramped_to_zero(o: Observed) -> bool:
    """The stop path ran: the last setpoints sent are all 0."""
    return o.log is not None and bool(np.all(o.log.command["p_sp_bar"][-5:] == 0.0))


def silent_board_bound(o: Observed) -> float:
    """``net.board_timeout_s`` + 2 outer periods [s] (module docstring)."""
    return float(o.cfg.net.board_timeout_s + 2 * o.cfg.timing.outer_dt_s)


def stale_capture_bound(o: Observed) -> float:
    """The supervisor's ``hold_time_s`` + 2 outer periods [s] (module docstring)."""
    return float(o.sup.config.hold_time_s + 2 * o.cfg.timing.outer_dt_s)


def heartbeat_bound(o: Observed) -> float:
    """``net.heartbeat_timeout_s`` + 1 outer period [s] (module docstring)."""
    return float(o.cfg.net.heartbeat_timeout_s + o.cfg.timing.outer_dt_s)


def keeps_running(*counted: str, stale: bool = False) -> Check:
    """Check: no protective stop, each of ``counted`` injected at least once, and (``stale``)
    datagrams dropped as stale by the stack."""

    def check(o: Observed) -> tuple[bool, str]:
        peak_ok, peak = _peak_ok(o)
        c = o.board.link_counts
        ok = o.sup.state is not State.STOPPED and o.event_time("protective_stop") is None
        ok = ok and all(c.get(k, 0) > 0 for k in counted) and peak_ok
        if stale:
            ok = ok and c.get("stale", 0) > 0
        shown = {k: c.get(k, 0) for k in (*counted, "stale")}
        return ok, f"state {o.sup.state.value}, events {len(o.sup.events)}, {shown}; {peak}"

    return check


def stops(board_alive: bool, bound: Callable[[Observed], float]) -> Check:
    """Check: *degraded* (the frames stop), then a protective stop within ``bound`` of the
    onset, the setpoints ramped to 0, the peak within limit + margin and, where the board still
    runs (``board_alive``), the chambers vented at the end."""

    def check(o: Observed) -> tuple[bool, str]:
        peak_ok, peak = _peak_ok(o)
        t, b = _stop_time(o), bound(o)
        p_now = float(o.board.pressure_now_bar.max())
        kinds = [e.kind for e in o.sup.events]
        ok = t is not None and 0.0 <= t <= b and _ramped_to_zero(o) and peak_ok
        ok = ok and (p_now < VENTED_BAR or not board_alive)
        ok = ok and kinds[:1] == ["degraded"] and "protective_stop" in kinds
        when = "no stop" if t is None else f"stop {t:.3f} s after the onset (bound {b:.3f} s)"
        now = f"p now {p_now:.2f} bar" if board_alive else "board gone"
        return ok, f"events {kinds}, {when}, ramped {_ramped_to_zero(o)}, {now}; {peak}"

    return check


def board_vents(o: Observed) -> tuple[bool, str]:
    """Check: the board vented within the heartbeat bound and the chambers exhausted."""
    peak_ok, peak = _peak_ok(o)
    t, b = o.board.vent_after_s, heartbeat_bound(o)
    p_now = float(o.board.pressure_now_bar.max())
    ok = t is not None and t <= b and p_now < VENTED_BAR and peak_ok
    when = "no vent" if t is None else f"vent {t:.3f} s after the last setpoint (bound {b:.3f} s)"
    return ok, f"{when}, p now {p_now:.2f} bar; {peak}"


LINK = "valve-board link"
STOP_SILENT = "degraded, then protective stop (silent board); setpoints ramp to 0"
CAPTURE = "motion-capture link"
LINK_TABLE: tuple[FaultRow, ...] = (
    FaultRow(
        "20 % packet loss", LINK, "keeps running; losses counted",
        keeps_running("loss_in", "loss_out"), link_faults=("loss=0.2", "seed=3"), kind="link",
    ),
    FaultRow(
        "duplicated packets", LINK, "keeps running; duplicates dropped as stale",
        keeps_running("duplicate", stale=True), link_faults=("duplicate=0.3", "seed=4"),
        kind="link",
    ),
    FaultRow(
        "reordered packets", LINK, "keeps running; overtaken ones dropped as stale",
        keeps_running("reorder", stale=True), link_faults=("reorder=0.3", "seed=5"),
        kind="link",
    ),
    FaultRow(
        "delay spikes of 50 ms", LINK, "keeps running; late ones dropped as stale",
        keeps_running("spike"), link_faults=("spike_probability=0.05", "spike_s=0.05", "seed=6"),
        kind="link",
    ),
    FaultRow(
        "board stalls for 200 ms", LINK, STOP_SILENT,
        stops(True, silent_board_bound), link_faults=(f"stall_at_s={AT_S}", "stall_s=0.2"),
        reaction="protective_stop", bound=silent_board_bound, kind="link",
    ),
    FaultRow(
        "server killed", LINK, STOP_SILENT,
        stops(False, silent_board_bound), link_faults=(f"crash_at_s={AT_S}",),
        reaction="protective_stop", bound=silent_board_bound, kind="link",
    ),
    FaultRow(
        "capture stream silent", CAPTURE, "degraded, then protective stop (R4)",
        stops(True, stale_capture_bound), link_faults=(f"mocap_silent_at_s={AT_S}",),
        reaction="protective_stop", bound=stale_capture_bound, kind="link",
    ),
    FaultRow(
        "capture stream frozen", CAPTURE, "degraded, then protective stop (stale frames, R4)",
        stops(True, stale_capture_bound),
        twin_faults=f"[{{kind: mocap_freeze, start_s: {AT_S}}}]",
        reaction="protective_stop", bound=stale_capture_bound, kind="link",
    ),
    FaultRow(
        "stack stops sending", LINK, "the board vents (heartbeat, R6) and the chambers exhaust",
        board_vents, stack_fault=StackFault("stack_silent", at_s=AT_S),
        reaction=BOARD_VENT, bound=heartbeat_bound, limit_s=1.2, kind="link",
    ),
)  # fmt: skip
"""The link rows, in the order they run after :data:`FAULT_TABLE`."""

FULL_TABLE: tuple[FaultRow, ...] = FAULT_TABLE + LINK_TABLE
"""The whole matrix of ``softarm faults``: the twin's faults, then the link's."""
