"""The grip-scheduled policy of the pick-and-place cycle built from the stack's configuration."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.allocation import BellowsGeometry
from softarm.config import StackConfig
from softarm.control.mass_estimator import MassEstimator, MassEstimatorConfig, RateLimiter
from softarm.control.release_timing import ReleaseTiming
from softarm.control.trial_gain import TrialGainReference, reference_for
from softarm.tasks.cycle import Cycle
from softarm.tasks.eject_boost import make_boost
from softarm.tasks.eject_landing import LandingResidual, UpdatedLandingResidual
from softarm.tasks.eject_schedule import EjectModel
from softarm.tasks.grip_policy import GripScheduledPolicy
from softarm.tasks.pick_elongation import elongation_loop
from softarm.tasks.release_sync import load_reference
from softarm.tasks.seal_search import SealSearch
from softarm.tasks.tracking import TrackingPolicy

Array = NDArray[np.float64]


def _levels(calibration: Mapping[str, Any] | None, tare: bool = False) -> dict[str, Any]:
    """The per-p̄ calibration (``pbar_bar``, ``gains``, ``biases_nm``) if stored, else none;
    with ``tare`` also its α balance (``alpha_biases_nm``, ``alpha_slopes_nm_kg``: the
    estimator's per-trial gain tare) if stored."""
    if not calibration or "pbar_bar" not in calibration:
        return {}
    out = {
        "pbar_levels_bar": tuple(float(v) for v in calibration["pbar_bar"]),
        "gains": tuple(float(v) for v in calibration["gains"]),
        "biases_nm": tuple(float(v) for v in calibration["biases_nm"]),
    }
    if tare and "alpha_biases_nm" in calibration:
        out["alpha_biases_nm"] = tuple(float(v) for v in calibration["alpha_biases_nm"])
        out["alpha_slopes_nm_kg"] = tuple(float(v) for v in calibration["alpha_slopes_nm_kg"])
    return out


def eject_model(cfg: StackConfig, model: Any) -> EjectModel:
    """The stack's ejection beliefs (``pick_and_place``) with the identified model's R0 and g."""
    ppc = cfg.pick_and_place
    return EjectModel(
        target_m=ppc.eject_landing_target_m,
        impulse_ns=ppc.eject_impulse_ns,
        impulse_rel_spread=ppc.eject_impulse_spread_rel,
        box_drop_m=ppc.box_drop_m,
        clearance_m=ppc.box_clearance_m,
        object_half_m=ppc.object_half_size_m,
        max_dalpha_deg=ppc.eject_max_dalpha_deg,
        radius_m=model.radius_m,
        gravity_m_s2=model.gravity_m_s2,
        place_alpha_deg=ppc.place_alpha_deg,
        place_beta_deg=ppc.place_beta_deg,
        swing_min_s=ppc.eject_swing_min_s,
        box_halfwidth_m=ppc.box_halfwidth_m,
    )


def policy_factory(
    cfg: StackConfig,
    model: Any,
    fb: Any,
    cycle: Cycle,
    calibration: Mapping[str, Any] | None = None,
    eject_residual: LandingResidual | UpdatedLandingResidual | None = None,
    release_timing: ReleaseTiming | None = None,
    gain_reference: TrialGainReference | None = None,
) -> Callable[[Mapping[str, Array]], TrackingPolicy] | None:
    """``make_policy`` for :class:`TrackingTrial`: the grip-scheduled policy with
    ``mass_schedule = "measured"``, None (the planned schedule) otherwise; ``calibration``
    (``gain``, ``bias_nm``) calibrates its mass estimator; ``eject_residual`` (the measured
    landing residual, :mod:`softarm.tasks.eject_landing`) enters the ejection schedule when the
    mass is unknown. With ``pick_and_place.release_ff`` the policies share ``release_timing`` (a
    new estimate from ``release_delay_s`` if None), which the trials update
    (:mod:`softarm.control.release_timing`). Each policy has its own seal search
    (``pick_and_place.seal_search_mm``, :mod:`softarm.tasks.seal_search`). With
    ``control.eject_boost`` the policies raise the loop gain around the ejection
    (:mod:`softarm.tasks.eject_boost`). With ``control.trial_gain_max_rel`` the policies share
    ``gain_reference`` (a fresh one if None; :mod:`softarm.control.trial_gain`)."""
    ppc = cfg.pick_and_place
    if ppc.mass_schedule != "measured":
        return None
    t = cycle.trajectory
    ramp = round(ppc.grip_ramp_s / t.dt_s)
    unknown = ppc.object_mass_prior_kg is not None
    prior = ppc.object_mass_prior_kg or (0.0, max(cfg.learning.mass_max_kg, cycle.mass_kg))
    me = ppc.mass_estimation
    # the estimator's settings are the config section's fields of the same names
    shared = {
        f.name: getattr(me, f.name) for f in fields(MassEstimatorConfig) if hasattr(me, f.name)
    }
    est_cfg = MassEstimatorConfig(
        **shared,
        dt_s=t.dt_s,
        gain=float(calibration["gain"]) if calibration else 1.0,
        bias_nm=float(calibration["bias_nm"]) if calibration else 0.0,
        **_levels(calibration, me.gain_tare),
        tare_stderr_max=me.calibration_stderr_rel,
    )
    rate = me.rate_limit_kg_s
    eject = eject_model(cfg, model)
    bellows = BellowsGeometry(cfg.arm.bellows_angles_deg)  # the measured pressures' ξ⁻¹

    timing = release_timing
    if ppc.release_ff and timing is None:
        timing = ReleaseTiming(ppc.release_delay_s, load=load_reference(cfg))

    boost = make_boost(cfg, model, fb, t)  # control.eject_boost (None: the cycle's gain)

    def search() -> SealSearch | None:
        if ppc.seal_search_mm <= 0:
            return None
        return SealSearch(
            ppc.seal_search_mm * 1e-3,
            cfg.arm.radius_m,
            math.radians(ppc.pick_beta_deg),
            max(4, round(ppc.seal_search_s / t.dt_s)),
            (t.phase("approach").stop, t.phase("retract").stop),
        )

    gain_ref = gain_reference  # shared by the trials
    if gain_ref is None:
        gain_ref = reference_for(fb.trial_gain_max_rel)

    def make(correction: Mapping[str, Array]) -> TrackingPolicy:
        return GripScheduledPolicy(
            model,
            fb,
            t,
            correction,
            cycle.vacuum,
            cfg.safety.max_pressure_bar,
            load_kg=cycle.mass_kg,
            release_start=t.phase("E").start,
            grip_on_bar=ppc.grip_on_bar,
            grip_off_bar=ppc.grip_off_bar,
            ramp_steps=ramp,
            confirm_by=t.phase("adhere").stop + round(ppc.grip_timeout_s / t.dt_s),
            retract_end=t.phase("retract").stop,
            estimator=MassEstimator(model, est_cfg, prior, bellows),
            limiter=RateLimiter(rate, t.dt_s, down_kg_s=me.rate_down_kg_s),
            use_estimate=unknown,
            eject=eject if ppc.eject_adapt else None,
            seal_on_bar=ppc.seal_on_bar,
            seal_lift_rad=math.radians(ppc.seal_lift_deg),
            seal_lift_steps=round(ppc.seal_lift_s / t.dt_s),
            elongation=elongation_loop(cfg, t),
            eject_residual=eject_residual if unknown else None,
            release=timing if ppc.release_ff else None,
            seal_search=search(),
            gain_reference=gain_ref,
            boost=boost,
        )

    return make
