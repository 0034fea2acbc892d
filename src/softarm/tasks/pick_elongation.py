"""The pick's elongation loop (:mod:`softarm.control.elongation`) from the stack's configuration."""

from __future__ import annotations

from softarm.config import StackConfig
from softarm.control.elongation import ElongationGains, ElongationLoop
from softarm.control.trajectories import Trajectory


def elongation_gains(cfg: StackConfig) -> ElongationGains:
    """The loop's reference, gains and clamp from the arm description and
    ``pick_and_place.elongation``: R0 = ``arm.radius_m`` at ``arm.radius_ref_pressure_bar``
    (default the low end of ``arm.pbar_range_bar``), slope ``arm.elongation_m_per_bar``, p̄ in
    [p̄_lo, min(p̄_hi + ``max_raise_bar``, ``safety.max_pressure_bar``)]."""
    arm, el = cfg.arm, cfg.pick_and_place.elongation
    lo, hi = arm.pbar_range_bar
    p0 = lo if arm.radius_ref_pressure_bar is None else arm.radius_ref_pressure_bar
    return ElongationGains(
        r0_m=arm.radius_m,
        slope_m_per_bar=arm.elongation_m_per_bar,
        pbar0_bar=p0,
        ki=el.ki,
        kp=el.kp,
        pbar_min_bar=lo,
        pbar_max_bar=min(hi + el.max_raise_bar, cfg.safety.max_pressure_bar),
    )


def elongation_loop(cfg: StackConfig, traj: Trajectory) -> ElongationLoop:
    """A fresh loop for one trial of the cycle ``traj`` (phases ``approach``, ``adhere``,
    ``retract``); open (δp̄ = 0, R and its reference only logged) with
    ``pick_and_place.elongation.mode = "feedforward"``."""
    app, adh, ret = traj.phase("approach"), traj.phase("adhere"), traj.phase("retract")
    return ElongationLoop(
        elongation_gains(cfg),
        traj.pbar_bar,
        active=(app.start, max(app.stop, adh.stop)),
        retract=(ret.start, ret.stop),
        closed=cfg.pick_and_place.elongation.mode == "feedback",
    )
