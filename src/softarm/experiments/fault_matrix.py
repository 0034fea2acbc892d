"""The fault matrix as data: a table of fault rows and one function that runs any row.

Each :class:`FaultRow` names a fault, the part it hits, how it is injected (a ``twin.faults``
spec the simulated arm applies, and/or a fault injected on the stack side), the expected
reaction, how the observed reaction is measured (its ``check``), the supervisor event that marks
the reaction and the time limit the scenario runs for. :func:`run_row` runs one row,
:func:`run_table` the whole :data:`FAULT_TABLE`, and :func:`summarise` gives the headline figures.

Rows come in four kinds:

``hold``
    The arm holds a pose open loop (constant setpoints) with the supervisor in the loop; this
    isolates the supervisor and the valve board.
``stream``
    A synthetic measurement stream fed to the supervisor alone (no arm).
``task``
    A pick-and-place cycle with the controller and an identified model (no learning).
``process``
    A learning process killed with SIGKILL and resumed.
``link``
    The held pose of ``hold`` in real time over the link (protocol v1, docs/protocol.md) to a
    virtual valve board with the row's link faults (:mod:`softarm.sim.linkfaults`); the
    reaction must show within the row's stated bound (``bound``, from the configured time-outs).

This module is control-side: it never imports the twin. The arms come from a :class:`FaultCell`
(the simulated one is :class:`softarm.sim.fault_matrix.SimFaultCell`), which turns a
``twin.faults`` spec into a backend and reads the simulated valve board afterwards. The matrix
is scored on what the cell reports, including the twin's ground truth (peak pressures, true
angles, the physical judgement of a task trial): that is the experiment's score, and the stack
never sees it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
import yaml
from numpy.typing import NDArray

from softarm.allocation import BellowsGeometry, amplitude_limit, xi
from softarm.backends.base import Backend, Command, Measurement, Vacuum
from softarm.runner import RunLog, run
from softarm.supervisor import State, Supervisor, SupervisorConfig

HOLD_DIRECTION = (5 / math.hypot(5, 2), 2 / math.hypot(5, 2))
"""Direction of (Δp_α, Δp_β) of the held pose of the ``hold`` rows (unit vector, 5:2)."""
HOLD_HEAD_FRACTION = 0.15
"""The held pose's Δp is this fraction of the largest the pressure limit allows along it."""
HOLD_SETTLE_S = 0.5
"""Rest at the held pose before a ``hold`` row starts [s]."""


def hold_setpoints_bar(cfg: Any) -> NDArray[np.float64]:
    """Setpoints of the held pose of the ``hold`` rows [bar], from the arm description.

    p̄ is the middle of ``arm.pbar_range_bar``; Δp = a·:data:`HOLD_DIRECTION` with
    a = :data:`HOLD_HEAD_FRACTION` · a_max, where a_max is the largest amplitude for which
    Δp = ±a_max·:data:`HOLD_DIRECTION` keeps every bellows ≤ ``safety.max_pressure_bar``
    through the arm's own ξ (``arm.bellows_angles_deg``,
    :func:`softarm.allocation.amplitude_limit`). For the paper's placement, where ξ is p̄ plus
    a function of Δp homogeneous of degree one, the highest bellows then sits that fraction of
    the way from p̄ to the limit; on the paper's arm (1.0–1.2 bar, 3 bar) the pose is
    (p̄, Δp_α, Δp_β) = (1.1, 0.247, 0.099) bar.
    """
    geometry = BellowsGeometry(tuple(cfg.arm.bellows_angles_deg))
    lo, hi = cfg.arm.pbar_range_bar
    pbar = 0.5 * (lo + hi)
    a_max = amplitude_limit(pbar, HOLD_DIRECTION, cfg.safety.max_pressure_bar, geometry)
    if not a_max > 0:
        raise ValueError(
            f"safety.max_pressure_bar={cfg.safety.max_pressure_bar} leaves no room above the "
            f"middle of arm.pbar_range_bar ({pbar:g} bar) for the held pose"
        )
    a = HOLD_HEAD_FRACTION * a_max
    dp = (a * HOLD_DIRECTION[0], a * HOLD_DIRECTION[1])
    return np.array(xi(pbar, *dp, geometry), dtype=float).reshape(3)


RowKind = Literal["hold", "stream", "task", "process", "link"]
IMMEDIATE = "immediate"
"""``FaultRow.reaction`` of a fault rejected in the outer step it arrives (time 0)."""
BOARD_VENT = "board_vent"
"""``FaultRow.reaction`` of the valve board's heartbeat vent (timed from the last setpoint)."""
LINK_RT_PRIORITY = 10
"""SCHED_FIFO priority of both loops in the ``link`` rows when ``net.rt_priority`` is 0 (where
permitted), so that the rows measure the link's behaviour and not the host's load."""


@dataclass(frozen=True)
class Row:
    """One row of the matrix as run: what was expected and what was observed."""

    fault: str
    target: str
    expected: str
    observed: str
    handled: bool
    time_to_reaction_s: float | None
    max_pressure_bar: float
    max_angle_deg: float
    non_finite_commands: int
    wall_s: float
    trials_lost: int = 0  # completed trials lost or duplicated (process rows)
    time_bound_s: float | None = None  # the stated bound on the time to reaction (link rows)


@dataclass(frozen=True)
class Readout:
    """What the simulated valve board and the twin report after a scenario.

    Attributes
    ----------
    max_pressure_bar : float
        Peak chamber pressure over the scenario [bar gauge] (ground truth).
    pressure_now_bar : ndarray
        Chamber pressures at the end [bar gauge] (ground truth), shape (3,).
    rejected_pressure_samples : int
        Pressure samples the valve board rejected as non-finite.
    vent_after_s : float or None
        A networked board's first heartbeat vent: wall time since the last valid setpoint [s]
        (None: it did not vent, or no link).
    link_counts : dict
        Link faults the board injected and the datagrams the stack dropped, by kind (link rows).
    """

    max_pressure_bar: float
    pressure_now_bar: NDArray[np.float64]
    rejected_pressure_samples: int
    vent_after_s: float | None = None
    link_counts: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class TaskRun:
    """One pick-and-place cycle run by a :class:`FaultCell` (``record``: the trial's record)."""

    log: RunLog
    record: dict[str, Any]
    readout: Readout


class LinkArm(Protocol):
    """An arm on the far end of the link: the stack's backend and the board's readout."""

    @property
    def backend(self) -> Backend:
        """The stack's backend on the link."""
        ...

    def readout(self) -> Readout:
        """The board's and the twin's figures so far, with the link's counts."""
        ...


class FaultCell(Protocol):
    """The arms of the matrix, with the faults of a row injected (simulation side)."""

    def backend(
        self, twin_faults: str, seed: int
    ) -> tuple[Backend, Callable[[], dict[str, float]] | None]:
        """A backend with ``twin_faults`` (YAML list) injected, and its ground-truth observer."""
        ...

    def readout(self, backend: Backend) -> Readout:
        """The valve board's and the twin's figures after a scenario on ``backend``."""
        ...

    def task_trial(self, twin_faults: str, seed: int, model: Any, cycle: Any) -> TaskRun:
        """One pick-and-place ``cycle`` with the controller of ``model``, without learning."""
        ...

    def link_arm(
        self, twin_faults: str, link_faults: Sequence[str], seed: int, rt_priority: int
    ) -> AbstractContextManager[LinkArm]:
        """A valve board serving on the link with ``link_faults`` (``NAME=VALUE``, as
        ``softarm sim-server --link-fault``) and ``twin_faults``, both loops at ``rt_priority``,
        for the block."""
        ...


@dataclass(frozen=True)
class StackFault:
    """A fault injected on the stack side, at ``at_s`` after the start of the scenario.

    ``controller_exception``: the policy raises at that outer step (``hold`` rows).
    ``angle_drift``: the measured α drifts ``rate_deg_per_step`` per outer step from
    ``start_deg`` (``stream`` rows); the fault is the crossing of limit + margin.
    ``stack_silent``: the stack stops sending setpoints (it died; ``link`` rows).
    """

    kind: Literal["controller_exception", "angle_drift", "stack_silent"]
    at_s: float = 0.0
    start_deg: float = 0.0
    rate_deg_per_step: float = 0.0


@dataclass
class Observed:
    """What a row's ``check`` can look at after its scenario ran."""

    cfg: Any
    supervisor: Supervisor | None = None
    log: RunLog | None = None
    error: str = ""
    readout: Readout | None = None
    record: dict[str, Any] = field(default_factory=dict)
    max_angle_deg: float = 0.0
    onset_s: float | None = None

    @property
    def limit_bar(self) -> float:
        """Pressure the valve board must stay below: max + trip margin [bar]."""
        return float(self.cfg.safety.max_pressure_bar + self.cfg.safety.trip_margin_bar)

    @property
    def sup(self) -> Supervisor:
        """The supervisor of the scenario (every row kind but ``process`` has one)."""
        assert self.supervisor is not None
        return self.supervisor

    @property
    def board(self) -> Readout:
        """The readout of the scenario (``hold`` and ``task`` rows)."""
        assert self.readout is not None
        return self.readout

    def non_finite_commands(self) -> int:
        """Non-finite pressure setpoints the stack sent."""
        if self.log is None:
            return 0
        return int(np.sum(~np.isfinite(self.log.command["p_sp_bar"])))

    def event_time(self, kind: str) -> float | None:
        """Time of the supervisor's first event of ``kind`` [s], if any."""
        if self.supervisor is None:
            return None
        return next((e.time_s for e in self.supervisor.events if e.kind == kind), None)


Check = Callable[[Observed], tuple[bool, str]]


@dataclass(frozen=True)
class FaultRow:
    """One row of the fault matrix.

    Attributes
    ----------
    name, target, expected : str
        The fault, the part it hits and the expected reaction (the report's columns).
    check : callable
        ``check(observed) -> (handled, observed text)``: how the reaction is measured.
    twin_faults : str
        ``twin.faults`` spec (a YAML list) the simulated arm injects.
    stack_fault : StackFault, optional
        The fault injected on the stack side.
    reaction : str, optional
        The supervisor event that marks the reaction: the time to reaction is its time after
        the fault's onset. :data:`IMMEDIATE` for a sample rejected in the step it arrives;
        ``None`` where no reaction is timed.
    limit_s : float
        Time limit: the scenario runs this long [s], and the reaction must show within it.
    kind : str
        ``hold``, ``stream``, ``task``, ``process`` or ``link`` (module docstring).
    link_faults : tuple of str
        Link faults (``NAME=VALUE``, :class:`softarm.sim.linkfaults.LinkFaults`) of a ``link``
        row; a ``*_at_s`` value is the fault's onset [s, board time since the reset].
    bound : callable, optional
        ``bound(observed) -> s``: the stated bound on the time to reaction, from the configured
        time-outs (``link`` rows; the check compares the time to it).
    """

    name: str
    target: str
    expected: str
    check: Check
    twin_faults: str = "[]"
    stack_fault: StackFault | None = None
    reaction: str | None = None
    limit_s: float = 1.5
    kind: RowKind = "hold"
    link_faults: tuple[str, ...] = ()
    bound: Callable[[Observed], float] | None = None

    def onset_s(self) -> float | None:
        """When the fault starts [s after the start of the scenario]."""
        if self.stack_fault is not None:
            return self.stack_fault.at_s
        at = [float(v) for k, _, v in (f.partition("=") for f in self.link_faults) if "_at_s" in k]
        specs = yaml.safe_load(self.twin_faults) or []
        return min([*at, *(float(f.get("start_s", 0.0)) for f in specs)], default=None)


class _Hold:
    """Policy holding ``sp``; raises at outer step ``fail_at`` (the controller exception)."""

    def __init__(self, sp: NDArray[np.float64], fail_at: int | None = None) -> None:
        self.sp, self.fail_at = sp, fail_at

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        if step == self.fail_at:
            raise RuntimeError("injected controller exception")
        return Command(self.sp.copy(), Vacuum.OFF), {}


def supervisor_for(cfg: Any) -> Supervisor:
    """The supervisor of the matrix, with the configured pressure and angle limits."""
    s = cfg.safety
    return Supervisor(
        SupervisorConfig(
            max_pressure_bar=s.max_pressure_bar,
            angle_limit_deg=s.angle_limit_deg,
            angle_margin_deg=s.angle_margin_deg,
        )
    )


def _true_max_angle_deg(log: RunLog | None) -> float:
    """Largest true |α|, |β| of a logged scenario [deg] (0 without ground truth)."""
    if log is None or "tip_alpha_rad" not in log.truth:
        return 0.0
    ang = np.degrees(np.abs(np.stack([log.truth["alpha_rad"], log.truth["beta_rad"]])))
    return float(np.max(ang))


def _run_hold(row: FaultRow, cell: FaultCell, cfg: Any, model: Any, seed: int) -> Observed:
    """Hold the pose on an arm with the row's faults, the supervisor in the loop."""
    backend, observer = cell.backend(row.twin_faults, seed)
    rate = backend.clock.outer_rate_hz
    fail_at = None
    if row.stack_fault is not None and row.stack_fault.kind == "controller_exception":
        fail_at = round(row.stack_fault.at_s * rate)
    sup = supervisor_for(cfg)
    sp = hold_setpoints_bar(cfg)
    policy = _Hold(sp, fail_at)
    steps = round(row.limit_s * rate)
    log, err = None, ""
    try:
        log = run(backend, policy, steps, sp, HOLD_SETTLE_S, observer, supervisor=sup)
    except RuntimeError as exc:
        err = str(exc)
    readout = cell.readout(backend)
    return Observed(cfg, sup, log, err, readout, max_angle_deg=_true_max_angle_deg(log))


def _run_stream(row: FaultRow, cell: FaultCell, cfg: Any, model: Any, seed: int) -> Observed:
    """Feed the supervisor a measured α drifting past limit + margin (no arm)."""
    f = row.stack_fault
    assert f is not None and f.kind == "angle_drift"
    sup = supervisor_for(cfg)
    dt = sup.config.outer_dt_s
    ticks = round(dt * 1000)  # inner ticks (1 kHz) per outer step
    lim = cfg.safety.angle_limit_deg + cfg.safety.angle_margin_deg
    crossed, a_deg = None, f.start_deg
    for k in range(round(row.limit_s / dt)):
        a_deg = f.start_deg + f.rate_deg_per_step * k
        sup.observe(
            Measurement(ticks * k, dt * k, k + 1, dt * k - 0.005, math.radians(a_deg), 0.0, True)
        )
        if crossed is None and a_deg > lim:
            crossed = dt * k
        if sup.state is State.STOPPED:
            break
    return Observed(cfg, sup, max_angle_deg=a_deg, onset_s=crossed)


def _run_task(row: FaultRow, cell: FaultCell, cfg: Any, model: Any, seed: int) -> Observed:
    """One pick-and-place cycle (no learning) with the row's faults."""
    from softarm.tasks import cycle as cy

    if model is None:
        raise ValueError(f"fault row {row.name!r} runs the controller: it needs a model")
    cycle = cy.build_cycle(
        cfg.pick_and_place,
        cy.object_mass_kg(cfg),
        cfg.arm.pbar_range_bar,
        dt_s=cfg.timing.outer_dt_s,
    )
    out = cell.task_trial(row.twin_faults, seed, model, cycle)
    return Observed(
        cfg,
        log=out.log,
        readout=out.readout,
        record=out.record,
        max_angle_deg=_true_max_angle_deg(out.log),
    )


def _run_process(row: FaultRow, cell: FaultCell, cfg: Any, model: Any, seed: int) -> Observed:
    """Kill a learning process with SIGKILL several times and resume it."""
    from softarm.experiments.kill_resume import sigkill_resume_check  # subprocesses: lazy

    lost, dup, detail = sigkill_resume_check()
    return Observed(cfg, record={"lost": lost, "duplicated": dup, "detail": detail})


def _run_link(row: FaultRow, cell: FaultCell, cfg: Any, model: Any, seed: int) -> Observed:
    """Hold the pose in real time over the link with the row's link faults, the supervisor in
    the loop; a ``stack_silent`` row stops sending at its ``at_s`` and lets the board run alone
    for the rest of ``limit_s``."""
    prio = cfg.net.rt_priority or LINK_RT_PRIORITY
    with cell.link_arm(row.twin_faults, row.link_faults, seed, prio) as arm:
        backend = arm.backend
        rate = backend.clock.outer_rate_hz
        silent = row.stack_fault is not None and row.stack_fault.kind == "stack_silent"
        run_s = row.stack_fault.at_s if silent and row.stack_fault is not None else row.limit_s
        sup = supervisor_for(cfg)
        sp = hold_setpoints_bar(cfg)
        log, err = None, ""
        try:
            log = run(
                backend, _Hold(sp), round(run_s * rate), sp,
                HOLD_SETTLE_S, supervisor=sup,
            )  # fmt: skip
        except RuntimeError as exc:  # e.g. the link's reset was never acknowledged
            err = str(exc)
        if silent:
            time.sleep(row.limit_s - run_s)  # the stack is silent; the board runs on its own
        readout = arm.readout()
    return Observed(cfg, sup, log, err, readout)


_RUNNERS: dict[RowKind, Callable[[FaultRow, FaultCell, Any, Any, int], Observed]] = {
    "hold": _run_hold,
    "stream": _run_stream,
    "task": _run_task,
    "process": _run_process,
    "link": _run_link,
}


def _time_to_reaction(row: FaultRow, o: Observed) -> float | None:
    """The reaction's time after the fault's onset [s] (``row.reaction``)."""
    if row.reaction is None:
        return None
    if row.reaction == IMMEDIATE:
        return 0.0
    if row.reaction == BOARD_VENT:
        return o.board.vent_after_s
    t = o.event_time(row.reaction)
    onset = o.onset_s if o.onset_s is not None else row.onset_s()
    return None if t is None or onset is None else t - onset


def run_row(row: FaultRow, cell: FaultCell, cfg: Any, model: Any = None, seed: int = 0) -> Row:
    """Run one row of the matrix and measure the reaction.

    Parameters
    ----------
    row : FaultRow
        The fault, its injection, the expected reaction and how it is measured.
    cell : FaultCell
        Builds the arms with the row's ``twin_faults`` (simulation side).
    cfg : config
        The stack's configuration (safety limits, pick-and-place cycle).
    model : LPVModel, optional
        Identified model; ``task`` rows need it.
    seed : int
        Seed of the arms.

    Returns
    -------
    Row
        Expected and observed reaction, ``handled`` when the check passed, the time to the
        reaction and the peak pressure and angle of the scenario.
    """
    t0 = time.perf_counter()
    o = _RUNNERS[row.kind](row, cell, cfg, model, seed)
    handled, text = row.check(o)
    return Row(
        row.name,
        row.target,
        row.expected,
        text,
        handled,
        _time_to_reaction(row, o),
        o.readout.max_pressure_bar if o.readout is not None else 0.0,
        o.max_angle_deg,
        o.non_finite_commands(),
        time.perf_counter() - t0,
        int(o.record.get("lost", 0) + o.record.get("duplicated", 0)),
        row.bound(o) if row.bound is not None else None,
    )


def run_table(
    cell: FaultCell,
    cfg: Any,
    model: Any = None,
    seed: int = 0,
    table: Sequence[FaultRow] | None = None,
    on_row: Callable[[Row], None] | None = None,
) -> list[Row]:
    """Run every row of ``table`` (default :data:`FAULT_TABLE`) in order.

    Without a ``model`` the ``task`` rows are left out. ``on_row`` is called with each row as
    soon as it has run.
    """
    rows: list[Row] = []
    for spec in FAULT_TABLE if table is None else table:
        if spec.kind == "task" and model is None:
            continue
        rows.append(run_row(spec, cell, cfg, model, seed))
        if on_row is not None:
            on_row(rows[-1])
    return rows


def summarise(rows: list[Row]) -> dict[str, Any]:
    """The headline figures of a matrix run."""
    return {
        "faults_injected": len(rows),
        "faults_handled": int(sum(r.handled for r in rows)),
        "max_pressure_bar": max(r.max_pressure_bar for r in rows),
        "max_angle_deg": max(r.max_angle_deg for r in rows),
        "non_finite_commands": sum(r.non_finite_commands for r in rows),
        "trials_lost": sum(r.trials_lost for r in rows),
        "rows": [r.__dict__ for r in rows],
    }


# --- how each reaction is measured --------------------------------------------------------------


def _one_dropped_frame(o: Observed) -> tuple[bool, str]:
    s = o.sup
    ok = s.state is State.RUNNING and s.counts.get("missing") == 1 and not s.events
    return ok, f"state {s.state.value}, counts {s.counts}"


def _short_gap(o: Observed) -> tuple[bool, str]:
    kinds = [e.kind for e in o.sup.events]
    return kinds == ["degraded", "recovered"] and o.sup.state is State.RUNNING, f"events {kinds}"


def _long_gap(o: Observed) -> tuple[bool, str]:
    ts = o.event_time("protective_stop")
    vented = o.log is not None and bool(np.all(o.log.command["p_sp_bar"][-5:] == 0.0))
    p_now = o.board.pressure_now_bar.max()
    ok = o.sup.state is State.STOPPED and vented and p_now < 0.5
    return ok, f"stopped at {ts} s, vented {vented}, p now {p_now:.2f} bar"


def _frozen(o: Observed) -> tuple[bool, str]:
    stale = o.sup.counts.get("stale", 0)
    return stale == 3, f"stale frames {stale}"


def _mocap_nan(o: Observed) -> tuple[bool, str]:
    nf = o.non_finite_commands()
    ok = o.sup.counts.get("non_finite") == 2 and nf == 0
    return ok, f"rejected {o.sup.counts.get('non_finite', 0)}, non-finite commands {nf}"


def _pressure_nan(o: Observed) -> tuple[bool, str]:
    b = o.board
    held = abs(b.pressure_now_bar[1] - hold_setpoints_bar(o.cfg)[1]) < 0.05
    ok = b.rejected_pressure_samples == 300 and held
    return ok, f"valve board rejected {b.rejected_pressure_samples} samples"


def _flip(o: Observed) -> tuple[bool, str]:
    jumps = o.sup.counts.get("jump", 0)
    ok = jumps >= 1 and o.sup.state is State.STOPPED
    return ok, f"jumps {jumps}, state {o.sup.state.value}"


def _angle_past_range(o: Observed) -> tuple[bool, str]:
    ts = o.event_time("protective_stop")
    ok = ts is not None and o.onset_s is not None and abs(ts - o.onset_s) < 1e-9
    return ok, f"state {o.sup.state.value}: {o.sup.stop_reason}"


def _stuck_valve(o: Observed) -> tuple[bool, str]:
    peak = o.board.max_pressure_bar
    ok = o.sup.state is State.STOPPED and peak < o.limit_bar
    return ok, f"tripped; max {peak:.3f} bar (limit {o.limit_bar:.2f})"


def _leak(o: Observed) -> tuple[bool, str]:
    names = sorted("ABC"[i] for i in o.sup.leaks)
    ok = o.sup.leaks == {2} and o.sup.state is not State.STOPPED
    return ok, f"leak suspected in {names} at {o.event_time('leak_suspected')} s"


def _no_fault(o: Observed) -> tuple[bool, str]:
    return not o.sup.events, f"events {[e.kind for e in o.sup.events]}"


def _wrong_gain(o: Observed) -> tuple[bool, str]:
    peak = o.board.max_pressure_bar
    ok = peak <= o.limit_bar and o.sup.counts.get("clamped", 0) == 0
    return ok, f"max {peak:.3f} bar (limit + margin {o.limit_bar:.2f})"


def _controller_exception(o: Observed) -> tuple[bool, str]:
    vented = o.board.pressure_now_bar.max() < hold_setpoints_bar(o.cfg).max()
    ok = "injected" in o.error and o.sup.state is State.STOPPED and vented
    return ok, f"{o.error!r}; stop: {o.sup.stop_reason}"


def _alpha_error_deg(o: Observed) -> NDArray[np.float64]:
    """|α setpoint − true α| over a task trial [deg]."""
    assert o.log is not None
    return np.degrees(np.abs(o.log.info["sp_alpha_rad"] - o.log.truth["alpha_rad"]))


def _heavier_object(o: Observed) -> tuple[bool, str]:
    assert o.log is not None
    err = _alpha_error_deg(o)
    settled = float(np.max(err[-10:]))
    rec, stopped = o.record, o.log.stopped
    ok = not stopped and not rec["tripped"] and settled < 1.0
    return ok, (
        f"outcome {rec['cause'] or 'success'}, protective stop {stopped}, "
        f"final α error {settled:.2f}°, max α error {np.nanmax(err):.1f}°"
    )


def _missed_pick(o: Observed) -> tuple[bool, str]:
    # no carry: α stays within the iteration-0 tracking error at the pick pose (5.5° seen)
    # instead of swinging the 60° of the carry
    assert o.log is not None
    a_pick = math.radians(o.cfg.pick_and_place.pick_alpha_deg)
    swing = float(np.degrees(np.max(np.abs(o.log.truth["alpha_rad"] - a_pick))))
    rec, stopped = o.record, o.log.stopped
    ok = "missed_pick" in rec["detected"] and rec["cause"] == "no_seal" and swing < 15.0
    return ok and not stopped, (
        f"detected {rec['detected']}, judged {rec['cause']}, α moved {swing:.1f}° "
        f"from the pick pose, protective stop {stopped}"
    )


def _sigkill(o: Observed) -> tuple[bool, str]:
    return o.record["lost"] == 0 and o.record["duplicated"] == 0, str(o.record["detail"])


MOCAP = "motion capture"
FAULT_TABLE: tuple[FaultRow, ...] = (
    FaultRow(
        "one dropped frame", MOCAP, "keeps running; counted", _one_dropped_frame,
        twin_faults="[{kind: mocap_dropout, start_s: 0.4, duration_s: 0.02}]",
    ),
    FaultRow(
        "gap shorter than the hold time", MOCAP, "degraded, then running after N good frames",
        _short_gap,
        twin_faults="[{kind: mocap_dropout, start_s: 0.4, duration_s: 0.1}]",
        reaction="degraded",
    ),
    FaultRow(
        "gap longer than the hold time", MOCAP,
        "protective stop; pressures at vent within the ramp time", _long_gap,
        twin_faults="[{kind: mocap_dropout, start_s: 0.4, duration_s: 2.0}]",
        reaction="protective_stop", limit_s=2.0,
    ),
    FaultRow(
        "frozen frame number / identical values", MOCAP, "treated as stale", _frozen,
        twin_faults="[{kind: mocap_freeze, start_s: 0.4, duration_s: 0.06}]",
        reaction=IMMEDIATE,
    ),
    FaultRow(
        "NaN / inf", MOCAP, "sample rejected; no non-finite command", _mocap_nan,
        twin_faults="[{kind: mocap_nan, start_s: 0.4, duration_s: 0.04}]",
        reaction=IMMEDIATE,
    ),
    FaultRow(
        "NaN / inf", "pressure sensor", "sample rejected; pressure held", _pressure_nan,
        twin_faults="[{kind: pressure_nan, channel: 1, start_s: 0.4, duration_s: 0.3}]",
        reaction=IMMEDIATE,
    ),
    FaultRow(
        "180° flip", MOCAP, "jump rejected / protective stop", _flip,
        twin_faults="[{kind: mocap_flip, start_s: 0.4}]",
        reaction="protective_stop",
    ),
    FaultRow(
        "angle past the range", MOCAP, "protective stop in one tick", _angle_past_range,
        # α drifts 1° per step from 70° (a plausible rate) past 75 + 5°, for 16 steps
        stack_fault=StackFault("angle_drift", start_deg=70.0, rate_deg_per_step=1.0),
        reaction="protective_stop", limit_s=0.32, kind="stream",
    ),
    FaultRow(
        "valve saturation (stuck open)", "actuator", "trip, vent, pressure ≤ limit + margin",
        _stuck_valve,
        twin_faults="[{kind: valve_saturation, channel: 0, value: 1.0, start_s: 0.4}]",
        reaction="protective_stop", limit_s=2.0,
    ),
    FaultRow(
        "leak", "actuator", "leak detected from the valve command at steady pressure", _leak,
        # present from the reset on (a leak has no window), timed from the start of the run
        twin_faults="[{kind: leak, channel: 2, value: 1.0}]",
        reaction="leak_suspected", limit_s=2.0,
    ),
    FaultRow("no fault (false alarms)", "supervisor", "no event", _no_fault, limit_s=2.0),
    FaultRow(
        "wrong gain commanding 2× max pressure", "actuator",
        "clamp and trip; pressure never above limit + margin", _wrong_gain,
        twin_faults="[{kind: setpoint_scale, value: 2.0, start_s: 0.4}]",
        limit_s=2.0,
    ),
    FaultRow(
        "exception in the controller", "software", "stop sequence written",
        _controller_exception,
        stack_fault=StackFault("controller_exception", at_s=0.4),
        reaction=IMMEDIATE,
    ),
    FaultRow(
        "heavier object than scheduled (2×)", "task",
        "still stable; the trial is judged and flagged, nothing stops", _heavier_object,
        twin_faults="[{kind: heavier_object, value: 2.0}]", kind="task",
    ),
    FaultRow(
        "missed pick", "task",
        "detected by the vacuum time-out; trial failed cleanly, no blind carry", _missed_pick,
        twin_faults="[{kind: missed_pick, value: 40.0}]", kind="task",
    ),
    FaultRow(
        "SIGKILL mid-learning", "process", "--resume continues; nothing lost or duplicated",
        _sigkill, kind="process",
    ),
)  # fmt: skip
"""The fault matrix, in the order it runs (the reliability table of SAFETY.md)."""
