r"""The pick-and-place cycle as a trial of the learning driver (:class:`CycleTrial`) and N
consecutive trials with a fixed correction (:func:`run_trials`).

Everything the learning decides comes from what the stack measures
(:func:`softarm.tasks.grip.measure_grip` and the policy's flags); the experiment's score is
called only after the trial is decided and only recorded.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.ilc import TrialOutcome
from softarm.ilc.lifted import output_window
from softarm.results import append_manifest, read_manifest, save_signals
from softarm.runner import RunLog
from softarm.tasks.cycle import Cycle
from softarm.tasks.cycle_record import (
    ScoreFn,
    cycle_score,
    eject_offsets,
    mass_record,
    score_record,
    trial_summary,
)
from softarm.tasks.elongation_record import elongation_record
from softarm.tasks.grip import GripDetector, measure_grip
from softarm.tasks.learning import TrackingTrial
from softarm.tasks.tracking import PRESSURE_KEYS

Array = NDArray[np.float64]


def _pick_only(mask: Mapping[str, Any], stop: int) -> dict[str, NDArray[np.bool_]]:
    """``mask`` with every lifted output from sample ``stop`` on masked (output j is sample
    j + 1)."""
    cut: dict[str, NDArray[np.bool_]] = {}
    for a, m in mask.items():
        arr = np.array(m, dtype=bool)
        arr[max(stop - 1, 0) :] = False
        cut[a] = arr
    return cut


def _masked(mask: Any, start: int, stop: int) -> NDArray[np.bool_]:
    """``mask`` with the lifted outputs of samples start..stop−1 masked (output j: sample j+1)."""
    arr = np.array(mask, dtype=bool)
    arr[max(start - 1, 0) : max(stop - 1, 0)] = False
    return arr


class CycleTrial:
    """Learning-driver trial function: a :class:`TrackingTrial` of the cycle, decided from
    measurements (:meth:`measure`), then scored (:meth:`run`).

    ``grip_on_bar``/``grip_off_bar`` are the grip thresholds of :class:`GripDetector`
    (``pick_and_place.grip_on_bar``/``grip_off_bar``). ``score`` is the experiment's judge
    (:class:`Score`); it is called only after the trial is decided, and only to record the score.
    After each call :attr:`last` holds the manifest record and :attr:`last_log` the run log.
    A measured deviation (missed pick, lost load) makes the outcome ``failed``: the driver learns
    from its phase I but never keeps its correction as the best (its error norm, over phase I
    only, is not comparable with a whole cycle's; on an arm with 30 % less actuation gain that
    norm chose a missed pick's correction, 2 of 30 trials). The driver judges the other trials
    by their error norm. :func:`~softarm.tasks.cycle_record.cycle_score` (RMS, worst (E) and
    seal-window errors) is recorded per trial (``cycle_score_deg``) but not used to judge: with
    objects of unknown mass, each iteration carrying its own object, the lowest single-trial
    score was an early iteration whose correction landed heavy objects short (24 of 30 trials;
    the last iteration's 30 of 30), and on the default arm it lost a marginal seal the norm's
    choice kept (149 against 150 of 150).

    ``unlearnt_seal`` (an object of unknown mass): the seal transient, from the measured seal to
    the end of the retract, is masked from the learning. The plant's load steps there before the
    schedule has the estimate, so that error differs from object to object; learnt, it becomes
    a pulse sized for the average object that rings the loaded resonance of the others.
    """

    def __init__(
        self,
        tracking: TrackingTrial,
        cycle: Cycle,
        *,
        grip_on_bar: float,
        grip_off_bar: float,
        score: ScoreFn | None = None,
        unlearnt_seal: bool = False,
    ) -> None:
        GripDetector(grip_on_bar, grip_off_bar)  # refuses inverted thresholds now
        self.unlearnt_seal = unlearnt_seal
        self.tracking = tracking
        self.cycle = cycle
        self.grip = (grip_on_bar, grip_off_bar)
        self.score = score
        self.last: dict[str, Any] | None = None
        self.last_log: RunLog | None = None

    @property
    def index(self) -> int:
        """Trial index handed to the backend's reset (its disturbances)."""
        return self.tracking.index

    @index.setter
    def index(self, value: int) -> None:
        self.tracking.index = value

    def measure(
        self, correction: Mapping[str, Array], index: int
    ) -> tuple[TrialOutcome, dict[str, Any]]:
        """Cycle ``index`` with ``correction`` [rad]: the learning outcome (validity and mask
        from the measurements only) and the measured part of the trial record."""
        out = self.tracking(dict(correction), index)
        log = self.tracking.last_log
        assert log is not None
        grip = measure_grip(log, self.cycle, *self.grip)
        detected = [k for k in ("missed_pick", "load_lost") if np.any(log.info.get(k, 0.0) > 0)]
        deviation = "missed_pick" if "missed_pick" in detected else grip.deviation
        if deviation is None and detected:
            deviation = detected[0]
        rec = {"index": self.index, **trial_summary(log, self.cycle)}
        rec["tripped"] = bool(out.info.get("tripped", False))
        rec["detected"] = detected  # what the grip supervision noticed during the trial
        mask = out.mask
        if deviation == "missed_pick" and out.valid and mask is not None:
            # A missed pick is the pick's own tracking error: learn from phase I (up to the end
            # of the retract) and mask the rest of the cycle, which ran without the object.
            mask = _pick_only(mask, self.tracking.traj.phase("I").stop)
            valid = True
        else:
            valid = out.valid and deviation is None
        rec["measured"] = {**grip.__dict__, "deviation": deviation, "learning_valid": valid}
        rec["mass"] = mass_record(log, self.cycle)
        rec["elongation"] = elongation_record(log, self.cycle)
        rec["pressure"] = {k: out.info[k] for k in PRESSURE_KEYS}  # the tracking trial's
        seal = rec["mass"].get("seal_sample")
        if self.unlearnt_seal and mask is not None and seal is not None:
            stop = self.tracking.traj.phase("retract").stop
            mask = {a: _masked(m, seal, stop) for a, m in mask.items()}
        self.last, self.last_log = rec, log
        info = {**out.info, "measured_deviation": deviation}
        # the learning sees the output relative to the mass-scheduled release pose: the serial
        # correction learns the tracking of the plan, not the per-object offset
        n = self.cycle.trajectory.n_samples
        offsets = {a: output_window(eject_offsets(log, a, n + 1), n) for a in out.outputs}
        outputs = {a: np.asarray(y, float) - offsets[a] for a, y in out.outputs.items()}
        fed = (
            None
            if out.fed is None
            else {a: np.asarray(f, float) - offsets[a] for a, f in out.fed.items() if a in offsets}
        )
        rec["cycle_score_deg"] = cycle_score(rec)  # recorded only (see the class docstring)
        failed = valid and deviation is not None  # a missed pick: learnt from, never the best
        # a lost load spoils the cycle as a protective stop does: the same correction repeats it
        fault = out.command_fault or deviation == "load_lost"
        outcome = TrialOutcome(
            outputs, valid, mask, info, out.actuation, failed=failed, fed=fed, command_fault=fault
        )
        return outcome, rec

    def run(
        self, correction: Mapping[str, Array], index: int
    ) -> tuple[TrialOutcome, dict[str, Any]]:
        """:meth:`measure`, then the score (if a judge is given) added to the record and to the
        outcome's notes (for the learning curves' per-iteration score)."""
        out, rec = self.measure(correction, index)
        scored = score_record(self.score() if self.score is not None else None)
        rec.update(scored)
        info = {**out.info, "success": scored["success"], "cause": scored["cause"]}
        judged = TrialOutcome(
            out.outputs, out.valid, out.mask, info, out.actuation, out.score, out.failed, out.fed,
            out.command_fault,
        )  # fmt: skip
        return judged, rec

    def __call__(self, correction: Mapping[str, Array], index: int) -> TrialOutcome:
        return self.run(correction, index)[0]


def run_trials(
    trial: CycleTrial,
    correction: Mapping[str, Array],
    n_trials: int,
    first_index: int,
    manifest: Path,
    on_trial: Callable[[dict[str, Any]], None] | None = None,
    signals_dir: Path | None = None,
) -> list[dict[str, Any]]:
    """``n_trials`` consecutive cycles with a fixed correction, one manifest line each.

    Trial i (0-based) resets the backend with index ``first_index + i``. Trials already in
    ``manifest`` (complete lines, a torn last line is ignored) are not run again, so a killed run
    continues where it stopped without duplicates. Returns all records in order. With
    ``signals_dir``, trial i's whole run log (pre-roll included; in real time with its
    ``info/rt_*`` and ``info/link_*`` per-step timing) is written to
    ``signals_dir/trial_IIII.h5`` (:func:`softarm.results.save_signals`). A real-time trial's
    file is written after the stage (or every :data:`SIGNALS_BATCH` trials, and on any exit):
    writing one takes 0.1-0.2 s, which between two trials would outlast the board's heartbeat
    and vent the arm while the next trial is prepared.
    """
    done = [r for r in read_manifest(manifest) if "trial" in r]
    for i, r in enumerate(done):
        if r["trial"] != i:
            raise ValueError(f"{manifest}: line {i + 1} is trial {r['trial']}, expected {i}")
    records = list(done[:n_trials])
    pending: list[tuple[int, RunLog]] = []
    try:
        for i in range(len(records), n_trials):
            _, rec = trial.run(correction, first_index + i)
            rec = {"trial": i, **rec}
            if signals_dir is not None and trial.last_log is not None:
                pending.append((i, trial.last_log))
                if not trial.last_log.realtime or len(pending) >= SIGNALS_BATCH:
                    _write_signals(signals_dir, pending, first_index)
            append_manifest(manifest, rec)
            records.append(rec)
            if on_trial is not None:
                on_trial(rec)
    finally:
        if signals_dir is not None:
            _write_signals(signals_dir, pending, first_index)
    return records


SIGNALS_BATCH = 50  # real-time trials whose signals are kept in memory before a write


def _write_signals(folder: Path, pending: list[tuple[int, RunLog]], first_index: int) -> None:
    """Write the pending trials' logs to ``folder/trial_IIII.h5`` (the folder made, and
    recorded in the run's ledger, by the first write) and empty the list."""
    for i, log in pending:
        attrs = {"trial": i, "index": first_index + i, "kind": "trial"}
        save_signals(folder / f"trial_{i:04d}.h5", log, attrs)
    pending.clear()
