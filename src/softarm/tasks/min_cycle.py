r"""The shortest pick-and-place cycle the valves allow: a lower bound from the arm description.

The cycle's phases run one after another (:mod:`softarm.tasks.cycle`); the bound of the period is
the sum of a lower bound of each phase,

.. math::

    T_{cycle} \ge \underbrace{\frac{\bar p_{hi} - \bar p_{lo}}{r_f}}_{\text{approach}}
    + t_{seal}
    + \underbrace{\frac{\bar p_{hi} - \bar p_{lo}}{r_v}}_{\text{retract}}
    + T^*_{carry}(m) + t_{eject} + T^*_{return}(0),

**bounded by the valves** (from the arm description and the identified model):

* approach and retract: p̄ = min(p) must rise to p̄_hi and fall back, so every bellows fills,
  then vents, by at least p̄_hi − p̄_lo at no more than r_f (``learning.valve_fill_rate_bar_s``)
  and r_v (``learning.valve_rate_bar_s``). The elongation's own dynamics are not in the
  identified model and can only add to this.
* carry and return: :func:`softarm.control.min_time.move_bound`, the rest-to-rest move of the
  pick → place angles with the object (mass m) and back without it, at p̄_lo, on the identified
  model (per moved axis; the larger of the two axes when both move).

**fixed by the task** (durations of the plan as it runs: after ``time_scale``, rounded to outer
samples, :func:`softarm.tasks.cycle.cycle_timing`; the stack has no model of the vacuum):

* t_seal: the adhere dwell ``pick_dwell_s`` × the pick scale (the cup seals and the grip is
  measured; a shortened cycle keeps it unscaled where the period allows,
  :func:`softarm.tasks.cycle.pick_scale`);
* t_eject: the ejection pulse ``eject_s`` (never time-scaled).

The holds (``pick_hold_s``, ``place_dwell_s``, ``release_hold_s``, the return hold) count as
zero: the moves of the bound end at rest. The β lift of the carry is not bounded (β's Δp is left
free by the move bound, so the lift costs nothing in it).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from softarm.allocation import BellowsGeometry
from softarm.arm_spec import gravity_direction
from softarm.config import StackConfig
from softarm.control.min_time import MoveBound, ValveLimits, move_bound
from softarm.model.lpv import LPVModel
from softarm.model.params import AXES
from softarm.tasks.cycle import approach_range, cycle_timing, object_mass_kg


@dataclass(frozen=True)
class CycleBound:
    """Lower bounds of the cycle's phases [s] and their sum (see the module docstring)."""

    approach_s: float
    seal_s: float
    retract_s: float
    carry_s: float
    eject_s: float
    return_s: float
    dt_s: float

    @property
    def valve_bounded_s(self) -> float:
        """Sum of the phases bounded by the valves [s]."""
        return self.approach_s + self.retract_s + self.carry_s + self.return_s

    @property
    def fixed_s(self) -> float:
        """Sum of the phases fixed by the task [s]."""
        return self.seal_s + self.eject_s

    @property
    def cycle_s(self) -> float:
        """The bound of the period [s]."""
        return self.valve_bounded_s + self.fixed_s

    def to_dict(self) -> dict[str, Any]:
        """The phase bounds, the two sums and the period, for JSON."""
        return {
            **asdict(self),
            "valve_bounded_s": self.valve_bounded_s,
            "fixed_by_task_s": self.fixed_s,
            "cycle_s": self.cycle_s,
        }


def valve_limits(cfg: StackConfig) -> ValveLimits:
    """The valves' rates and the pressure limits from the configuration.

    Raises
    ------
    ValueError
        ``learning.valve_rate_bar_s`` = 0 (no venting limit stated: nothing to bound with).
    """
    lr = cfg.learning
    if lr.valve_rate_bar_s <= 0:
        raise ValueError(
            "learning.valve_rate_bar_s = 0 states no venting limit; the minimum-time bound needs "
            "the valves' rates (> 0 bar/s)"
        )
    return ValveLimits(
        fill_rate_bar_s=lr.valve_fill_rate_bar_s,
        vent_rate_bar_s=lr.valve_rate_bar_s,
        max_pressure_bar=cfg.safety.max_pressure_bar,
        dp_limit_bar=cfg.control.dp_limit_bar,
    )


def _move(
    cfg: StackConfig,
    model: LPVModel,
    start: tuple[float, float],
    end: tuple[float, float],
    mass_kg: float,
    dt_s: float,
) -> float:
    """Largest per-axis bound of the move start → end (α, β) [deg]."""
    lim = valve_limits(cfg)
    geo = BellowsGeometry(cfg.arm.bellows_angles_deg)
    g = gravity_direction(cfg.arm.orientation)
    pbar = cfg.arm.pbar_range_bar[0]
    times = [0.0]
    for i, ax in enumerate(AXES):
        if start[i] == end[i]:
            continue
        b: MoveBound = move_bound(
            model,
            lim,
            axis=ax,
            start_deg=start[i],
            end_deg=end[i],
            pbar_bar=pbar,
            mass_kg=mass_kg,
            geometry=geo,
            gravity_dir=g,
            other_deg=start[1 - i],
            dt_s=dt_s,
        )
        times.append(b.time_s)
    return max(times)


def cycle_bound(cfg: StackConfig, model: LPVModel, *, dt_s: float = 1e-3) -> CycleBound:
    """The lower bound of the pick-and-place period for ``cfg`` on the identified ``model``."""
    pp, lr = cfg.pick_and_place, cfg.learning
    lo, hi = approach_range(pp, cfg.arm.pbar_range_bar)
    valve_limits(cfg)
    plan = cycle_timing(pp, cfg.timing.outer_dt_s)
    pick = (pp.pick_alpha_deg, pp.pick_beta_deg)
    place = (pp.place_alpha_deg, pp.place_beta_deg)
    return CycleBound(
        approach_s=(hi - lo) / lr.valve_fill_rate_bar_s,
        seal_s=plan.pick_dwell_s,
        retract_s=(hi - lo) / lr.valve_rate_bar_s,
        carry_s=_move(cfg, model, pick, place, object_mass_kg(cfg), dt_s),
        eject_s=plan.eject_s,
        return_s=_move(cfg, model, place, pick, 0.0, dt_s),
        dt_s=dt_s,
    )
