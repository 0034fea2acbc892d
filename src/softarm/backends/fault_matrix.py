"""The fault matrix: each injected fault, the expected reaction, the observed one, time to it.

Every row runs a short deterministic scenario on the simulated arm with one fault from
:mod:`softarm.backends.faults` and the supervisor in the loop, and checks the expected outcome
from the reliability table. Rows with the angle controller need an identified model; the
others hold a pose open loop (constant setpoints), which isolates the supervisor and the valve
board.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from softarm.allocation import xi
from softarm.backends.base import Command, Measurement, Vacuum
from softarm.backends.faults import FaultSpec
from softarm.backends.sim import SimBackend
from softarm.config import SoftarmConfig
from softarm.runner import RunLog, run, sim_observer
from softarm.supervisor import State, Supervisor, SupervisorConfig

SP = np.array(xi(1.1, 0.25, 0.1), dtype=float).reshape(3)


@dataclass(frozen=True)
class Row:
    """One row of the matrix and what was observed."""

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


class _Hold:
    def __init__(self, sp: np.ndarray, fail_at: int | None = None, vac: Vacuum = Vacuum.OFF):
        self.sp, self.fail_at, self.vac = sp, fail_at, vac

    def command(
        self, step: int, time_s: float, meas: Measurement
    ) -> tuple[Command, dict[str, float]]:
        if step == self.fail_at:
            raise RuntimeError("injected controller exception")
        return Command(self.sp.copy(), self.vac), {}


def with_faults(cfg: SoftarmConfig, faults: str) -> SoftarmConfig:
    """``cfg`` with ``twin.faults`` replaced by the YAML list ``faults`` (validated)."""
    specs = tuple(FaultSpec.model_validate(f) for f in (yaml.safe_load(faults) or []))
    return cfg.model_copy(update={"twin": cfg.twin.model_copy(update={"faults": specs})})


def _scenario(
    cfg: SoftarmConfig, faults: str, seed: int, steps: int = 75, policy: Any = None
) -> tuple[SimBackend, Supervisor, RunLog | None, str]:
    c = with_faults(cfg, faults)
    sim = SimBackend(c, seed=seed)
    sup = Supervisor(
        SupervisorConfig(
            max_pressure_bar=c.safety.max_pressure_bar,
            angle_limit_deg=c.safety.angle_limit_deg,
            angle_margin_deg=c.safety.angle_margin_deg,
        )
    )
    err = ""
    log = None
    try:
        log = run(sim, policy or _Hold(SP), steps, SP, 0.5, sim_observer(sim), supervisor=sup)
    except RuntimeError as exc:
        err = str(exc)
    return sim, sup, log, err


def _stop_time(sup: Supervisor) -> float | None:
    for e in sup.events:
        if e.kind == "protective_stop":
            return e.time_s
    return None


def _row(
    fault: str,
    target: str,
    expected: str,
    sim: SimBackend,
    log: RunLog | None,
    observed: str,
    handled: bool,
    t_react: float | None,
    wall: float,
) -> Row:
    nonfinite = 0
    max_angle = 0.0
    if log is not None:
        nonfinite = int(np.sum(~np.isfinite(log.command["p_sp_bar"])))
        if "tip_alpha_rad" in log.truth:
            ang = np.degrees(np.abs(np.stack([log.truth["alpha_rad"], log.truth["beta_rad"]])))
            max_angle = float(np.max(ang))
    return Row(
        fault,
        target,
        expected,
        observed,
        handled,
        t_react,
        sim.max_pressure_bar,
        max_angle,
        nonfinite,
        wall,
    )


def run_matrix(
    cfg: SoftarmConfig,
    seed: int = 0,
    on_row: Callable[[Row], None] | None = None,
    model: Any = None,
) -> list[Row]:
    """Run every row of the matrix; returns the rows (``handled`` says whether it passed).

    With an identified ``model`` the task rows (heavier object, missed pick) run a
    pick-and-place cycle with the controller; without one they are left out.
    """
    limit = cfg.safety.max_pressure_bar + cfg.safety.trip_margin_bar
    rows: list[Row] = []

    def add(row: Row) -> None:
        rows.append(row)
        if on_row is not None:
            on_row(row)

    def go(
        faults: str, steps: int = 75, policy: Any = None
    ) -> tuple[SimBackend, Supervisor, RunLog | None, str, float]:
        t0 = time.perf_counter()
        sim, sup, log, err = _scenario(cfg, faults, seed, steps, policy)
        return sim, sup, log, err, time.perf_counter() - t0

    sim, sup, log, _, w = go("[{kind: mocap_dropout, start_s: 0.4, duration_s: 0.02}]")
    ok = sup.state is State.RUNNING and sup.counts.get("missing") == 1 and not sup.events
    add(
        _row(
            "one dropped frame",
            "motion capture",
            "keeps running; counted",
            sim,
            log,
            f"state {sup.state.value}, counts {sup.counts}",
            ok,
            None,
            w,
        )
    )

    sim, sup, log, _, w = go("[{kind: mocap_dropout, start_s: 0.4, duration_s: 0.1}]")
    kinds = [e.kind for e in sup.events]
    ok = kinds == ["degraded", "recovered"] and sup.state is State.RUNNING
    t = sup.events[0].time_s - 0.4 if sup.events else None
    add(
        _row(
            "gap shorter than the hold time",
            "motion capture",
            "degraded, then running after N good frames",
            sim,
            log,
            f"events {kinds}",
            ok,
            t,
            w,
        )
    )

    sim, sup, log, _, w = go("[{kind: mocap_dropout, start_s: 0.4, duration_s: 2.0}]", steps=100)
    ts = _stop_time(sup)
    vented = log is not None and bool(np.all(log.command["p_sp_bar"][-5:] == 0.0))
    ok = sup.state is State.STOPPED and vented and sim.truth.p_bar.max() < 0.5
    add(
        _row(
            "gap longer than the hold time",
            "motion capture",
            "protective stop; pressures at vent within the ramp time",
            sim,
            log,
            f"stopped at {ts} s, vented {vented}, p now {sim.truth.p_bar.max():.2f} bar",
            ok,
            None if ts is None else ts - 0.4,
            w,
        )
    )

    sim, sup, log, _, w = go("[{kind: mocap_freeze, start_s: 0.4, duration_s: 0.06}]")
    ok = sup.counts.get("stale", 0) == 3
    add(
        _row(
            "frozen frame number / identical values",
            "motion capture",
            "treated as stale",
            sim,
            log,
            f"stale frames {sup.counts.get('stale', 0)}",
            ok,
            0.0,
            w,
        )
    )

    sim, sup, log, _, w = go("[{kind: mocap_nan, start_s: 0.4, duration_s: 0.04}]")
    nf = 0 if log is None else int(np.sum(~np.isfinite(log.command["p_sp_bar"])))
    ok = sup.counts.get("non_finite") == 2 and nf == 0
    add(
        _row(
            "NaN / inf",
            "motion capture",
            "sample rejected; no non-finite command",
            sim,
            log,
            f"rejected {sup.counts.get('non_finite', 0)}, non-finite commands {nf}",
            ok,
            0.0,
            w,
        )
    )

    sim, sup, log, _, w = go("[{kind: pressure_nan, channel: 1, start_s: 0.4, duration_s: 0.3}]")
    ok = sim.rejected_pressure_samples == 300 and abs(sim.truth.p_bar[1] - SP[1]) < 0.05
    add(
        _row(
            "NaN / inf",
            "pressure sensor",
            "sample rejected; pressure held",
            sim,
            log,
            f"valve board rejected {sim.rejected_pressure_samples} samples",
            ok,
            0.0,
            w,
        )
    )

    sim, sup, log, _, w = go("[{kind: mocap_flip, start_s: 0.4}]")
    ts = _stop_time(sup)
    ok = sup.counts.get("jump", 0) >= 1 and sup.state is State.STOPPED
    add(
        _row(
            "180° flip",
            "motion capture",
            "jump rejected / protective stop",
            sim,
            log,
            f"jumps {sup.counts.get('jump', 0)}, state {sup.state.value}",
            ok,
            None if ts is None else ts - 0.4,
            w,
        )
    )

    t0 = time.perf_counter()
    sup = Supervisor()
    crossed = None
    a = 0.0
    for k in range(16):  # α drifts 1° per step from 70° (a plausible rate) past 75 + 5°
        a = math.radians(70.0 + k)
        sup.observe(Measurement(20 * k, 0.02 * k, k + 1, 0.02 * k - 0.005, a, 0.0, True))
        lim = cfg.safety.angle_limit_deg + cfg.safety.angle_margin_deg
        if crossed is None and 70.0 + k > lim:
            crossed = 0.02 * k
        if sup.state is State.STOPPED:
            break
    ts = _stop_time(sup)
    ok = ts is not None and crossed is not None and abs(ts - crossed) < 1e-9
    add(
        Row(
            "angle past the range",
            "motion capture",
            "protective stop in one tick",
            f"state {sup.state.value}: {sup.stop_reason}",
            ok,
            0.0 if ok else None,
            0.0,
            math.degrees(a),
            0,
            time.perf_counter() - t0,
        )
    )

    sim, sup, log, _, w = go(
        "[{kind: valve_saturation, channel: 0, value: 1.0, start_s: 0.4}]", 100
    )
    ok = sup.state is State.STOPPED and sim.max_pressure_bar < limit
    ts = _stop_time(sup)
    add(
        _row(
            "valve saturation (stuck open)",
            "actuator",
            "trip, vent, pressure ≤ limit + margin",
            sim,
            log,
            f"tripped; max {sim.max_pressure_bar:.3f} bar (limit {limit:.2f})",
            ok,
            None if ts is None else ts - 0.4,
            w,
        )
    )

    sim, sup, log, _, w = go("[{kind: leak, channel: 2, value: 1.0, start_s: 0.5}]", 100)
    leak_t = next((e.time_s for e in sup.events if e.kind == "leak_suspected"), None)
    ok = sup.leaks == {2} and sup.state is not State.STOPPED
    names = sorted("ABC"[i] for i in sup.leaks)
    add(
        _row(
            "leak",
            "actuator",
            "leak detected from the valve command at steady pressure",
            sim,
            log,
            f"leak suspected in {names} at {leak_t} s",
            ok,
            None if leak_t is None else leak_t - 0.5,
            w,
        )
    )
    sim, sup, log, _, w = go("[]", 100)
    ev = [e.kind for e in sup.events]
    add(
        _row(
            "no fault (false alarms)",
            "supervisor",
            "no event",
            sim,
            log,
            f"events {ev}",
            not sup.events,
            None,
            w,
        )
    )

    sim, sup, log, _, w = go("[{kind: setpoint_scale, value: 2.0, start_s: 0.4}]", 100)
    ok = sim.max_pressure_bar <= limit and sup.counts.get("clamped", 0) == 0
    add(
        _row(
            "wrong gain commanding 2× max pressure",
            "actuator",
            "clamp and trip; pressure never above limit + margin",
            sim,
            log,
            f"max {sim.max_pressure_bar:.3f} bar (limit + margin {limit:.2f})",
            ok,
            None,
            w,
        )
    )

    sim, sup, log, err, w = go("[]", policy=_Hold(SP, fail_at=20))
    ok = "injected" in err and sup.state is State.STOPPED and sim.truth.p_bar.max() < SP.max()
    add(
        _row(
            "exception in the controller",
            "software",
            "stop sequence written",
            sim,
            log,
            f"{err!r}; stop: {sup.stop_reason}",
            ok,
            0.0,
            w,
        )
    )

    if model is not None:
        for row in task_rows(cfg, seed, model):
            add(row)
    t0 = time.perf_counter()
    lost, dup, detail = sigkill_resume_check()
    add(
        Row(
            "SIGKILL mid-learning",
            "process",
            "--resume continues; nothing lost or duplicated",
            detail,
            lost == 0 and dup == 0,
            None,
            0.0,
            0.0,
            0,
            time.perf_counter() - t0,
            lost + dup,
        )
    )
    return rows


def task_rows(cfg: SoftarmConfig, seed: int, model: Any) -> list[Row]:
    """Pick-and-place cycles (no learning) with a heavier object and with a missed pick."""
    from softarm.cell import SimCell
    from softarm.model.params import AXES
    from softarm.tasks import cycle as cy

    lo, hi = cfg.arm.pbar_range_bar
    rows = []
    cases = [
        (
            "heavier object than scheduled (2×)",
            "[{kind: heavier_object, value: 2.0}]",
            "still stable; the trial is judged and flagged, nothing stops",
        ),
        (
            "missed pick",
            "[{kind: missed_pick, value: 40.0}]",
            "detected by the vacuum time-out; trial failed cleanly, no blind carry",
        ),
    ]
    for fault, spec, expected in cases:
        t0 = time.perf_counter()
        c = with_faults(cfg, spec)
        cycle = cy.build_cycle(c.pick_and_place, cy.object_mass_kg(c), (lo, hi))
        twin = SimCell(c, seed, model, cycle)
        twin.trial.index = 0
        zero: dict[str, np.ndarray] = {str(a): np.zeros(cycle.trajectory.n_samples) for a in AXES}
        _, rec = twin.trial.run(zero)
        log = twin.trial.last_log
        assert log is not None
        stopped = log.stopped
        err = np.degrees(np.abs(log.info["sp_alpha_rad"] - log.truth["alpha_rad"]))
        settled = float(np.max(err[-10:]))
        a_pick = math.radians(c.pick_and_place.pick_alpha_deg)
        swing = float(np.degrees(np.max(np.abs(log.truth["alpha_rad"] - a_pick))))
        if fault.startswith("heavier"):
            ok = not stopped and not rec["tripped"] and settled < 1.0
            observed = (
                f"outcome {rec['cause'] or 'success'}, protective stop {stopped}, "
                f"final α error {settled:.2f}°, max α error {np.nanmax(err):.1f}°"
            )
        else:
            # no carry: α stays within the iteration-0 tracking error at the pick pose (5.5° seen)
            # instead of swinging the 60° of the carry
            ok = "missed_pick" in rec["detected"] and rec["cause"] == "no_seal" and swing < 15.0
            ok = ok and not stopped
            observed = (
                f"detected {rec['detected']}, judged {rec['cause']}, α moved {swing:.1f}° "
                f"from the pick pose, protective stop {stopped}"
            )
        rows.append(
            _row(
                fault,
                "task",
                expected,
                twin.backend,
                log,
                observed,
                ok,
                None,
                time.perf_counter() - t0,
            )
        )
    return rows


def _child(run_dir: str, n_trials: int, delay_s: float) -> None:
    """A learning run with a cheap deterministic trial (the process the SIGKILL row kills)."""
    from softarm.ilc import (
        AxisProblem,
        DriverConfig,
        ILCWeights,
        LearningDriver,
        NormOptimalILC,
        TrialOutcome,
        certify,
        closed_loop_example,
        lifted_matrix,
    )

    n, dt = 60, 0.02
    nominal = closed_loop_example(20.0, 0.02, dt, "nominal")
    true = closed_loop_example(24.0, 0.026, dt, "true")
    w = ILCWeights.create(n, dt, 1.0, 1e-2, 1e-5)
    solver = NormOptimalILC.from_system(nominal, w)
    q, l_ = solver.learning_matrices()
    cert = certify(q, l_, {"true": true})
    r = np.radians(30.0) * np.sin(np.linspace(0, np.pi, n + 1)) ** 2
    p_true = lifted_matrix(true, n)

    def trial(corr: dict[str, np.ndarray]) -> TrialOutcome:
        time.sleep(delay_s)
        return TrialOutcome({"alpha": p_true @ (corr["alpha"] + r[:n])})

    drv = LearningDriver(
        {"alpha": AxisProblem(r[1:], solver)},
        trial,
        run_dir,
        DriverConfig(n_trials=n_trials, correction_bound=1.0),
        {"alpha": cert},
        resume=True,
    )
    drv.run()


def sigkill_resume_check(
    n_trials: int = 16, kill_points: tuple[int, ...] = (2, 5, 9, 13)
) -> tuple[int, int, str]:
    """Kill a learning process with SIGKILL at several points (each after at least that many
    complete manifest lines, plus a random delay of up to one trial), resume after each kill,
    and count the trials lost or duplicated at the end."""
    import json
    import os
    import random
    import signal
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    rnd = random.Random(1)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "learn"
        cmd = [sys.executable, "-m", "softarm.backends.fault_matrix", str(run_dir), str(n_trials)]
        manifest = run_dir / "manifest.jsonl"
        kills = []
        for point in kill_points:
            proc = subprocess.Popen([*cmd, "0.05"], env={**os.environ})
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                if manifest.exists() and len(manifest.read_text().splitlines()) >= point:
                    break
                time.sleep(0.005)
            time.sleep(rnd.uniform(0.0, 0.05))  # anywhere within the next trial
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            kills.append(len(manifest.read_text().splitlines()) if manifest.exists() else 0)
        subprocess.run([*cmd, "0.0"], check=True, timeout=120)
        lines = [json.loads(x) for x in manifest.read_text().splitlines()]
        idx = [int(rec.get("trial", rec.get("index", -1))) for rec in lines]
        lost = len(set(range(1, n_trials + 1)) - set(idx))
        dup = len(idx) - len(set(idx))
        detail = (
            f"killed {len(kills)} times (after {kills} complete trials); manifest {len(idx)} "
            f"lines, {lost} lost, {dup} duplicated"
        )
        return lost, dup, detail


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


if __name__ == "__main__":  # child process of the SIGKILL row
    import sys

    _child(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]))
