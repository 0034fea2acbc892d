r"""Pick-and-place trials and joint learning over the whole cycle (paper Sec. VI-B).

A *cycle trial* is one learning trial (:class:`softarm.tasks.learning.TrackingTrial`: reset with
the trial's own disturbances, pre-roll, the cycle with its gripper commands and the current
serial correction). Everything the learning and the task decide comes from what the stack
measures (:func:`measure_grip`): the cup pressure (a grip measured by the end of the pick, its
loss before the release, its end after the ejection), the motion capture's frame validity, and
the supervisor's and the grip-scheduled policy's flags (trip, protective stop, ``missed_pick``,
``load_lost``).

For learning, a trial whose measured grip differs from the plan (``load_lost``: grip lost in
transit; ``not_released``: grip still measured after the ejection) is a *bad trial*: its errors
do not belong to the planned mass schedule, so the driver skips its update. A *missed pick* (no
grip measured) still teaches the pick: phase I is learnt, the rest of the cycle is masked. A
trial that carried and released the object is a valid learning trial whatever became of the
object afterwards: its tracking errors are exactly what the learning must remove.

The experiment's *score* is separate: an optional callable handed in by the caller returns a
:class:`Score` (on the twin: the simulator's physical verdict from its ground truth — seal, tray
collision, landing in the box; this module never sees the twin). It is called after the trial has
been decided, stored in the trial record as ``success``/``cause``/``landing_offset_m`` with
``score_source``, and never read by the learning or the task logic.

Errors are :math:`e_n = SP_n - y_n` of the measured angles [deg]; the (E) errors are
:math:`\max_{n \in E} |e_n|` over the ejection phase and, "during and after" (paper Fig. 10),
over (E) plus the release hold.

The pieces live in short modules, re-exported here: :mod:`softarm.tasks.grip` (the measured
grip), :mod:`softarm.tasks.grip_policy` (the grip-scheduled policy),
:mod:`softarm.tasks.policy_factory` (it, from the configuration), :mod:`softarm.tasks.cycle_record`
(a trial's record and score), :mod:`softarm.tasks.cycle_trial` (the learning trial and the
consecutive trials); this module keeps the summaries over trials.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from softarm.model.params import AXES
from softarm.tasks.cycle_record import (
    Score,
    ScoreFn,
    cycle_errors,
    eject_offsets,
    mass_record,
    score_record,
    trial_summary,
    window_max,
)
from softarm.tasks.cycle_trial import CycleTrial, _masked, _pick_only, run_trials
from softarm.tasks.grip import MIN_VALID_FRAMES, GripDetector, MeasuredGrip, measure_grip
from softarm.tasks.grip_policy import GripScheduledPolicy
from softarm.tasks.policy_factory import policy_factory

__all__ = [
    "MIN_VALID_FRAMES",
    "PAPER",
    "CycleTrial",
    "GripDetector",
    "GripScheduledPolicy",
    "MeasuredGrip",
    "Score",
    "ScoreFn",
    "_masked",
    "_pick_only",
    "converged",
    "cycle_errors",
    "eject_offsets",
    "learning_curves",
    "mass_record",
    "measure_grip",
    "policy_factory",
    "run_trials",
    "score_record",
    "summarize",
    "trial_summary",
    "window_max",
]

# Paper Sec. VI-B (real arm): 50 of 50 consecutive successes, (E) max errors ≈ 0.5°, 2.78 s.
PAPER = {
    "successes": 50,
    "trials": 50,
    "eject_max_error_deg": {"alpha": 0.5, "beta": 0.5},
    "cycle_time_s": 2.78,
    "joint_iterations": 33,
    "iteration0": "uncontrolled deposition without learning (no rate given)",
}


def _per_axis(
    records: list[dict[str, Any]], key: str, reduce: Callable[[Any], Any]
) -> dict[str, float | None] | None:
    """``reduce`` over the records of ``record[key][axis]`` per axis (None: no records)."""
    if not records:
        return None
    vals = {
        a: [r[key][a] for r in records if r.get(key) and r[key].get(a) is not None] for a in AXES
    }  # a record of an older run may lack the key
    return {a: (float(reduce(v)) if v else None) for a, v in vals.items()}


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Score counts and (E) errors of trial records.

    ``successes``, ``failures`` by cause and the longest run of consecutive successes come from
    the records' score (``success``/``cause``; ``unscored`` when no judge scored a trial). The
    (E) errors [deg] are over the *successful* trials (``*_worst``, ``*_mean``; None when there
    is none) and over all trials (``*_worst_all_trials``), where a failed trial's hold error
    would dominate.
    """
    causes: dict[str, int] = {}
    run = best = 0
    for r in records:
        if r["success"]:
            run += 1
            best = max(best, run)
        else:
            run = 0
            c = "unscored" if r["success"] is None else r["cause"] or "unknown"
            causes[c] = causes.get(c, 0) + 1
    ok = [r for r in records if r["success"]]
    e, post = "eject_max_error_deg", "post_eject_max_error_deg"
    return {
        "trials": len(records),
        "successes": len(ok),
        "success_rate": len(ok) / len(records) if records else None,
        "failures": causes,
        "max_consecutive_successes": best,
        "eject_max_error_deg_worst": _per_axis(ok, e, np.nanmax),
        "eject_max_error_deg_mean": _per_axis(ok, e, np.nanmean),
        "eject_max_error_deg_worst_all_trials": _per_axis(records, e, np.nanmax),
        "post_eject_max_error_deg_worst": _per_axis(ok, post, np.nanmax),
        "post_eject_max_error_deg_worst_all_trials": _per_axis(records, post, np.nanmax),
        "return_max_error_deg_worst": _per_axis(ok, "return_max_error_deg", np.nanmax),
        "return_max_error_deg_mean": _per_axis(ok, "return_max_error_deg", np.nanmean),
    }


def pressure_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Over all ``records`` (:func:`softarm.tasks.tracking.command_pressures`): the highest
    bellows setpoint [bar], the samples the clip to the pressure limits cut, in how many
    records, and the highest measured bellows pressure [bar]; None where no record has them (an
    older run)."""
    p = [r["pressure"] for r in records if r.get("pressure")]
    top = [v["setpoint_max_bar"] for v in p if v.get("setpoint_max_bar") is not None]
    cut = [v["clamped_samples"] for v in p if v.get("clamped_samples") is not None]
    meas = [m for v in p if (m := v.get("measured_max_bar")) is not None and math.isfinite(m)]
    return {
        "setpoint_max_bar": float(np.nanmax(top)) if top else None,
        "measured_max_bar": float(max(meas)) if meas else None,
        "clamped_samples": int(sum(cut)) if cut else None,
        "clamped_records": sum(1 for c in cut if c > 0) if cut else None,
    }


def learning_curves(history: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-iteration RMS and max error [deg] per axis of the driver's history (None if skipped)."""
    rms = {a: [h["axes"][a]["rms_deg"] if h["valid"] else None for h in history] for a in AXES}
    mx = {a: [h["axes"][a]["max_deg"] if h["valid"] else None for h in history] for a in AXES}
    return {
        "rms_error_deg": rms,
        "max_error_deg": mx,
        "valid": [bool(h["valid"]) for h in history],
        "success": [h.get("info", {}).get("success") for h in history],
        "cause": [h.get("info", {}).get("cause") for h in history],
        "measured_deviation": [h.get("info", {}).get("measured_deviation") for h in history],
        "actions": [h.get("action") for h in history],
    }


def converged(history: list[dict[str, Any]], rel: float, window: int = 3) -> bool:
    """True when over the last ``window`` valid iterations the summed RMS error improved by less
    than ``rel`` (relative) per iteration; never when ``rel`` is 0."""
    if rel <= 0:
        return False
    v = [sum(h["axes"][a]["rms_deg"] for a in AXES) for h in history if h["valid"]]
    if len(v) < window + 1:
        return False
    tail = v[-window - 1 :]
    return all(b > a * (1.0 - rel) for a, b in itertools.pairwise(tail))
