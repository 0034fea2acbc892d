r"""One pick-and-place trial's record: its score, (E) errors and mass estimate.

Errors are :math:`e_n = SP_n - y_n` of the measured angles [deg] (the set point including the
policy's logged offsets); the (E) errors are :math:`\max_{n \in E} |e_n|` over the ejection
phase and, "during and after" (paper Fig. 10), over (E) plus the release hold.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.model.params import AXES
from softarm.runner import RunLog
from softarm.tasks.cycle import Cycle
from softarm.tasks.learning import preroll_samples

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Score:
    """The experiment's score of one trial, from outside the stack (never read by it).

    On the twin this is the simulator's physical verdict from its ground truth (seal, tray
    collision, landing in the box: :func:`softarm.twin.scene.judge`); on hardware it could be an
    operator's or a camera's. ``source`` names who judged.
    """

    success: bool
    cause: str | None
    landing_offset_m: tuple[float, float] | None
    source: str
    truth: Mapping[str, Any] | None = None  # the judge's ground truth, e.g. the object's mass


ScoreFn = Callable[[], Score | None]  # None: nobody can judge (hardware)


def eject_offsets(log: RunLog, axis: str, n: int) -> Array:
    """The offsets the policy added to the set point of ``axis`` [rad], rows 0..n−1: the
    release pose (``eject_offset_<axis>_rad``) plus the seal lift (``seal_lift_<axis>_rad``,
    :mod:`softarm.tasks.seal`) and the seal search (``seal_search_<axis>_rad``,
    :mod:`softarm.tasks.seal_search`); zeros for what it logged none of."""
    out = np.zeros(n)
    for key in (f"eject_offset_{axis}_rad", f"seal_lift_{axis}_rad", f"seal_search_{axis}_rad"):
        v = log.info.get(key)
        if v is not None:
            out = out + np.asarray(v[:n], dtype=float)
    return out


def cycle_errors(log: RunLog, cycle: Cycle) -> dict[str, Array]:
    """SP − measured [deg] per axis on the cycle samples (pre-roll cut; NaN on invalid frames).

    ``log`` row n is trajectory sample n (the trial runs N + 1 rows; the extra one is dropped).
    """
    n = cycle.trajectory.n_samples
    pre = preroll_samples(cycle.trajectory)
    valid = log.measured["valid"][:n] > 0.5
    out: dict[str, Array] = {}
    for a in AXES:
        sp = np.asarray(getattr(cycle.trajectory, f"{a}_rad"), dtype=float)
        sp = sp + eject_offsets(log, a, n)
        y = np.where(valid, log.measured[f"{a}_rad"][:n], np.nan)
        out[a] = np.degrees(sp - y)[max(pre - 1, 0) :]
    return out


def window_max(err: Mapping[str, Array], cycle: Cycle, window: slice) -> dict[str, float]:
    """max |e| [deg] per axis over ``window`` (indices of the pre-rolled trajectory)."""
    pre = max(preroll_samples(cycle.trajectory) - 1, 0)
    out: dict[str, float] = {}
    for a in AXES:
        e = err[a][window.start - pre : window.stop - pre]
        e = e[np.isfinite(e)]
        out[a] = float(np.max(np.abs(e))) if e.size else math.nan
    return out


def trial_summary(log: RunLog, cycle: Cycle) -> dict[str, Any]:
    """Measured part of a trial's record: (E) errors, seal-window errors (phases ``approach``
    and ``adhere``), return errors (phases ``return`` and ``return_hold``), cycle RMS/max
    errors [deg]."""
    err = cycle_errors(log, cycle)
    t = cycle.trajectory
    e_win = t.phase("E")
    post = slice(e_win.start, t.phase("release").stop)
    seal = slice(t.phase("approach").start, t.phase("adhere").stop)
    back = slice(t.phase("return").start, t.phase("return_hold").stop)
    rms, mx = {}, {}
    for a in AXES:
        e = err[a][np.isfinite(err[a])]
        rms[a] = float(np.sqrt(np.mean(e**2))) if e.size else math.nan
        mx[a] = float(np.max(np.abs(e))) if e.size else math.nan
    return {
        "eject_max_error_deg": window_max(err, cycle, e_win),
        "post_eject_max_error_deg": window_max(err, cycle, post),
        "seal_max_error_deg": window_max(err, cycle, seal),
        "return_max_error_deg": window_max(err, cycle, back),
        "rms_error_deg": rms,
        "max_error_deg": mx,
    }


def cycle_score(rec: Mapping[str, Any]) -> float | None:
    r"""The stack's own judgement of one cycle from its measured record (lower is better) [deg]:

    .. math:: s = \sqrt{\textstyle\sum_{a \in \{\alpha, \beta\}}
              \mathrm{RMS}_a^2 + \max_{E} |e_a|^2 + \max_{seal} |e_a|^2}

    the cycle's RMS error, the worst error at the ejection (where the object leaves: it decides
    the landing) and the worst error over ``approach`` + ``adhere`` (the cup seals only within
    about a degree), each an angle error of the axis, added in quadrature. None when the stack
    measured a deviation (``rec["measured"]["deviation"]``: a missed pick, a lost load) or an
    error is not finite: such a cycle failed by the stack's own measure, and a norm over its
    remaining samples (a missed pick masks all after phase I) is not comparable with a whole
    cycle's. The experiment's score (the twin's verdict) is never used.
    """
    if (rec.get("measured") or {}).get("deviation") is not None:
        return None
    total = 0.0
    for key in ("rms_error_deg", "eject_max_error_deg", "seal_max_error_deg"):
        for a in AXES:
            v = float(rec[key][a])
            if not math.isfinite(v):
                return None
            total += v * v
    return math.sqrt(total)


def mass_record(log: RunLog, cycle: Cycle) -> dict[str, Any]:
    """The mass estimate of a trial from the policy's logged values (measurements only): the
    estimate, its σ and the scheduled load at the start of the ejection [kg], the first sample
    after the seal at which σ fell below 10 % of the estimate (time to converge, from the seal
    [s]), the release-pose offset [deg] and the landing residual the policy measured at the
    start of the ejection [m] (:mod:`softarm.tasks.eject_landing`; None if not measured)."""
    info = log.info
    if "mass_est_kg" not in info:
        return {}
    t = cycle.trajectory
    e = t.phase("E").start
    est, sig = np.asarray(info["mass_est_kg"]), np.asarray(info["mass_sigma_kg"])
    grip = np.asarray(info.get("sealed", info.get("grip", np.zeros_like(est))))
    seal = int(np.argmax(grip > 0)) if np.any(grip[:e] > 0) else None
    conv = None
    if seal is not None:
        ok = np.nonzero((sig[seal:e] <= 0.1 * np.maximum(est[seal:e], 1e-9)) & (sig[seal:e] > 0))
        conv = float(ok[0][0] * t.dt_s) if ok[0].size else None
    res = [
        float(np.asarray(info.get(f"eject_residual_{c}_m", [np.nan] * (e + 1)))[e]) for c in "yz"
    ]
    return {
        "eject_residual_m": res if all(math.isfinite(v) for v in res) else None,
        "estimate_at_eject_kg": float(est[e]),
        "sigma_at_eject_kg": float(sig[e]),
        "scheduled_at_eject_kg": float(info["mass_sched_kg"][e]),
        "seal_sample": seal,
        "time_to_converge_s": conv,
        "eject_offset_deg": [
            float(np.degrees(info["eject_offset_alpha_rad"][e])),
            float(np.degrees(info["eject_offset_beta_rad"][e])),
        ],
        "eject_release_rate_deg_s": float(
            np.degrees(np.asarray(info.get("eject_release_rate_rad_s", np.zeros(e + 1)))[e])
        ),
    }


def score_record(score: Score | None) -> dict[str, Any]:
    """The score's fields of a trial record (``success`` None: nobody scored the trial)."""
    if score is None:
        return {
            "success": None,
            "cause": None,
            "landing_offset_m": None,
            "score_source": None,
            "truth": None,
        }
    return {
        "success": score.success,
        "cause": score.cause,
        "landing_offset_m": score.landing_offset_m,
        "score_source": score.source,
        "truth": dict(score.truth) if score.truth is not None else None,
    }
