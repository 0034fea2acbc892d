r"""Which joint-learning iteration's correction the trials keep: the lowest tracking norm among
the iterations whose *measured* landing is within the stack's landing target.

The driver's best (:mod:`softarm.ilc.driver`) judges tracking only, the error norm over the
whole cycle. The trials repeat the kept correction, so they also repeat where it lands the
object: on an arm with a 100 Hz, 10 ms motion capture (seed 0) the lowest norm (0.153 against a
median of 0.200) was the one iteration whose object missed the box, and 28 of the 30 trials with
its correction missed it too. The stack measured that landing itself, so the rule judges every
iteration also by it, from measurements and beliefs only (never the twin's score).

Measured landing of iteration j (the stack's own figures, record ``mass`` of
:func:`softarm.tasks.cycle_record.mass_record`): the schedule's planned landing, the ballistic
model of :mod:`softarm.tasks.eject_schedule` for the release the plan held at (E) (offset
(δα, δβ) and planned rate β̇ of the record, the scheduled mass m), plus the landing residual
:math:`r_j` the policy measured from the tip state at the release
(:mod:`softarm.tasks.eject_landing`):

.. math::  \ell_j(I) = \ell_{plan}(m, \delta\alpha, \delta\beta, \dot\beta, I) + r_j,
           \qquad w_j = \max_{I \in \mathcal I} \max(|\ell_{j,y}(I)|, |\ell_{j,z}(I)|)

over the ejector's impulses :math:`\mathcal I = \{I(1 + s\,\sigma_{rel})\}`, s ∈ {−1.5, 0, 1.5}
(:func:`~softarm.tasks.eject_schedule.spread_impulses`; σ of the mass estimate only where the
schedule used it, an object of unknown mass) — the same worst landing the schedule chose the
release pose by, now with the measured state. The threshold is the schedule's own,
``pick_and_place.eject_landing_target_m`` (20 mm): iteration j *lands* when
:math:`w_j \le \max(\text{target}, w^{plan}_j)`, with :math:`w^{plan}_j` the same worst at
:math:`r_j = 0` (the plan's own promise, above the target only where no release pose reaches it,
e.g. a light object without the swing). Nothing is tuned to a run.

Rule (:func:`choose`): among the iterations the driver judged (valid, not measured as failed),
the lowest score (error norm) of those that land; if none lands, the smallest :math:`w_j`
(where the object goes decides a trial; tracking alone does not); if no iteration has a
measured landing (no ejection schedule), the driver's best.

With the decreasing step (``pick_and_place.joint_step_decay_start``, :func:`softarm.ilc.driver.
step_size`) the correction is a running average, and the *last* judged iteration that lands is
kept instead (``last=True``): one trial's score carries the non-repetitive spread, so the lowest
one picks a lucky trial, not a better correction. Measured (campaign cell relearn/gain-30, 30
trials from the same learnt state): the lowest norm kept iteration 6 of 33 (score 0.174 against
0.22–0.29 over the last half) and 28 of 30 trials succeeded; the last landing iteration, 30 of
30. The candidates are the last half of the judged trials (the first half is the learning's
transient); if none of them lands, the closest of them. Measured on the −30 % valve arm
(relearn/valve-30): every iteration after the 6th measured 29–44 mm against the 20 mm target,
and the last landing one over all iterations, the 6th, gave 0 of 30 trials (tray collisions).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from softarm.tasks.eject_schedule import EjectModel, measured_landing_offset, spread_impulses

RULE_LANDS = "lowest norm landing within target"
RULE_LAST = "last landing within target"
RULE_CLOSEST_LATE = "closest landing of the last half (none within target)"
RULE_CLOSEST = "closest landing (none within target)"
RULE_BEST = "best"


@dataclass(frozen=True)
class Landing:
    """Measured landing of one iteration: at the nominal impulse (y, z) [m], the worst
    :math:`w` [m] over the ejector's spread and the plan's own worst :math:`w^{plan}` [m] (the
    same without the residual; module docstring)."""

    y_m: float
    z_m: float
    worst_m: float
    planned_worst_m: float = 0.0

    def lands(self, target_m: float) -> bool:
        r""":math:`w \le \max(\text{target}, w^{plan})`."""
        return self.worst_m <= max(target_m, self.planned_worst_m)


def measured_landing(
    em: EjectModel, record: Mapping[str, Any], use_sigma: bool = False
) -> Landing | None:
    """The landing of a trial record from its ``mass`` block (planned release + measured
    residual, module docstring); None when the residual was not measured. ``use_sigma``: widen
    the impulse spread by the estimate's σ, as the schedule does for an unknown mass."""
    mass = record.get("mass") or {}
    r, m = mass.get("eject_residual_m"), mass.get("scheduled_at_eject_kg")
    if r is None or m is None or not m > 0:
        return None
    da, db = (math.radians(float(v)) for v in mass.get("eject_offset_deg") or (0.0, 0.0))
    rate = math.radians(float(mass.get("eject_release_rate_deg_s") or 0.0))
    th = (math.radians(em.place_alpha_deg) + da, math.radians(em.place_beta_deg) + db)
    sigma = float(mass.get("sigma_at_eject_kg") or 0.0) if use_sigma else 0.0

    def land(impulse: float, res: tuple[float, float]) -> tuple[float, float]:
        y, z = measured_landing_offset(em, float(m), th, (0.0, rate), impulse)
        return y + res[0], z + res[1]

    def worst(res: tuple[float, float]) -> float:
        return max(max(abs(y), abs(z)) for y, z in (land(i, res) for i in impulses))

    impulses = spread_impulses(em, m, sigma)
    measured = (float(r[0]), float(r[1]))
    y0, z0 = land(em.impulse_ns, measured)
    return Landing(y0, z0, worst(measured), worst((0.0, 0.0)))


def choose(
    scores: Mapping[int, float],
    landings: Mapping[int, Landing | None],
    target_m: float,
    best: int | None,
    last: bool = False,
) -> tuple[int | None, str]:
    """(trial, rule) kept: ``scores`` [trial -> driver score] of the judged trials,
    ``landings`` [trial -> measured landing], ``best`` the driver's best; ``last``: the latest
    landing trial rather than the lowest score (module docstring)."""
    measured = {k: w for k in scores if (w := landings.get(k)) is not None}
    lands = [k for k, w in measured.items() if w.lands(target_m)]
    if last and (late := _last_half(measured)):
        late_lands = [k for k in late if measured[k].lands(target_m)]
        if late_lands:
            return max(late_lands), RULE_LAST
        return min(late, key=lambda k: (measured[k].worst_m, k)), RULE_CLOSEST_LATE
    if lands:
        return min(lands, key=lambda k: (scores[k], k)), RULE_LANDS
    if measured:
        return min(measured, key=lambda k: (measured[k].worst_m, k)), RULE_CLOSEST
    return best, RULE_BEST


def _last_half(measured: Mapping[int, Landing]) -> list[int]:
    """The judged trials with a measured landing in the last half of their order (the running
    average of the decreasing step; the first half is the learning's transient)."""
    ks = sorted(measured)
    return ks[len(ks) // 2 :]


def landing_table(
    em: EjectModel, records: Sequence[Mapping[str, Any]], use_sigma: bool = False
) -> dict[int, Landing | None]:
    """Driver trial number (iteration + 1) -> measured landing, for the joint learning's
    ``iterations.jsonl`` records (only their ``iteration`` and ``mass`` blocks are read)."""
    return {int(r["iteration"]) + 1: measured_landing(em, r, use_sigma) for r in records}
