"""The stack's frozen configuration tree, a strict loader and dotted overrides.

:class:`StackConfig` holds every section the stack may read (timing, arm, safety, pressure loop,
control, experiments, learning, pick-and-place). It knows nothing of the simulated arm: this
module never imports :mod:`softarm.twin`. A configuration file may also hold the simulator's
``twin:`` section beside these; :mod:`softarm.simconfig` reads such a file whole and hands the
stack its :class:`StackConfig`.

A configuration file is YAML (``.yaml``/``.yml``) or TOML (``.toml``) holding any subset of the
tree; unknown keys are errors. ``--set a.b.c=value`` overrides one leaf (the value is parsed
as YAML, so ``--set twin.effects.flex_mode=false`` works). Every error names the field and the
allowed range; :class:`ConfigError` carries the message for the command line.
"""

from __future__ import annotations

import math
import re
import typing
from pathlib import Path
from typing import Any, Literal, Self, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from softarm import fileload
from softarm.arm_spec import (
    PAPER_ANGLES_DEG,
    PRESSURE_UNITS,
    balance_weights,
    check_geometry_keys,
    lever_directions,
    to_bar,
)
from softarm.net.config import Net

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A configuration value or file is invalid; the message names the field."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Timing(_Frozen):
    """Rates of the multi-rate loop (see :mod:`softarm.timing`)."""

    inner_rate_hz: int = Field(1000, ge=100, le=20000, description="pressure loops, physics hold")
    outer_rate_hz: int = Field(50, ge=1, le=1000, description="angle controller")
    command_delay_ticks: int = Field(0, ge=0, le=100, description="setpoint transport delay")

    @model_validator(mode="after")
    def _divides(self) -> Timing:
        if self.inner_rate_hz % self.outer_rate_hz:
            raise ValueError(
                f"timing.outer_rate_hz={self.outer_rate_hz} must divide "
                f"timing.inner_rate_hz={self.inner_rate_hz}"
            )
        if self.command_delay_ticks >= self.inner_rate_hz // self.outer_rate_hz:
            raise ValueError("timing.command_delay_ticks must be shorter than one outer step")
        return self

    @property
    def outer_dt_s(self) -> float:
        """The outer period [s]: the sample time of every trajectory and of the controller."""
        return 1.0 / self.outer_rate_hz


class Arm(_Frozen):
    """What the user knows about the arm without identification (weighed, measured, mounted).

    Pressures are in bar internally. ``pressure_unit`` (bar, kPa or psi) is the unit of the
    unit-free pressure keys of this section (``pbar_range``); keys ending in ``_bar`` are always
    bar. Both are input only: the saved configuration holds ``pbar_range_bar`` in bar.
    ``orientation`` is the direction of gravity in the arm's base frame, a name or a vector
    (:mod:`softarm.arm_spec` states which axis gravity loads for each name).
    """

    link_mass_kg: float = Field(0.2, gt=0, le=5, description="M, weighed; paper Sec. II")
    radius_m: float = Field(0.3479, gt=0.05, le=2, description="R0, measured; paper Fig. 9")
    elongation_m_per_bar: float = Field(
        0.030,
        gt=0,
        le=0.5,
        description="dR/dp̄, measured [m/bar]; paper Fig. 9 (347.9 -> 353.9 mm "
        "for p̄ 1.0 -> 1.2 bar)",
    )
    radius_ref_pressure_bar: float | None = Field(
        None, ge=0, le=5, description="p̄ at which R = radius_m [bar]; None: pbar_range_bar low end"
    )
    load_mass_kg: float = Field(0.2, ge=0, le=5, description="object mass, weighed")
    pbar_range_bar: tuple[float, float] = Field(
        (1.0, 1.2), description="operating range of p̄ [bar]; paper Sec. V-B"
    )
    pressure_unit: Literal["bar", "kPa", "psi"] = Field(
        "bar", exclude=True, description="unit of pbar_range (input only; internally bar)"
    )
    pbar_range: tuple[float, float] | None = Field(
        None, exclude=True, description="p̄ range in pressure_unit (input only); sets pbar_range_bar"
    )
    bellows_angles_deg: tuple[float, float, float] = Field(
        PAPER_ANGLES_DEG,
        description="φ_A, φ_B, φ_C around the joint axis [deg]; paper Fig. 2: 0, 120, 240",
    )
    orientation: str | tuple[float, float, float] = Field(
        "upright",
        description="gravity direction in the base frame: upright (paper), hanging, lying, "
        "pointing_down, pointing_up, or a vector [x, y, z]",
    )
    gravity_m_s2: float = Field(9.81, ge=0, le=30, description="g [m/s²], stored in model.json")

    @model_validator(mode="before")
    @classmethod
    def _units(cls, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("pbar_range") is None:
            return data
        if "pbar_range_bar" in data:
            raise ValueError("give arm.pbar_range (in arm.pressure_unit) or arm.pbar_range_bar")
        unit = data.get("pressure_unit", "bar")
        if unit not in PRESSURE_UNITS:
            return data  # the field validator names the allowed units
        rng = data["pbar_range"]
        if not isinstance(rng, list | tuple) or len(rng) != 2:
            raise ValueError(f"arm.pbar_range must be two numbers [{unit}], got {rng!r}")
        bar = tuple(to_bar(v, unit) for v in rng)
        hint, units = _pressure_unit_hint(bar) if unit == "bar" else ("", [])
        if hint:
            given = "" if "pressure_unit" in data else " (arm.pressure_unit not given: bar)"
            raise ValueError(
                f"arm.pbar_range: {list(rng)} read in bar{given} is outside 0 <= lo < hi <= 5 "
                f"bar; {hint}: set arm.pressure_unit={' or '.join(units)}"
            )
        return {**data, "pbar_range_bar": bar}

    @model_validator(mode="after")
    def _range(self) -> Arm:
        lo, hi = self.pbar_range_bar
        if not 0 <= lo < hi <= 5:
            hint, units = _pressure_unit_hint((lo, hi))
            if hint:
                hint = (
                    f"; {hint}: give arm.pbar_range_bar in bar, or arm.pbar_range with "
                    f"arm.pressure_unit={' or '.join(units)}"
                )
            raise ValueError(
                f"arm.pbar_range_bar must satisfy 0 <= lo < hi <= 5 [bar], got {lo}, {hi}{hint}"
            )
        check_geometry_keys(self.bellows_angles_deg, self.orientation, "arm")
        return self


def _pressure_unit_hint(rng: tuple[float, ...]) -> tuple[str, list[str]]:
    """For a p̄ range of 10 or more that fits in 0-5 bar read in kPa or psi (the units
    ``arm.pressure_unit`` takes): ``("the values look like kPa (0.8-1.4 bar)", ["kPa"])``;
    ``("", [])`` otherwise."""
    lo, hi = min(rng), max(rng)
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi < 10:
        return "", []  # in bar, or too small to be kPa or psi of a plausible range (0.1-5 bar)
    units = [u for u, f in PRESSURE_UNITS.items() if u != "bar" and lo >= 0 and 0.1 <= hi / f <= 5]
    parts = [f"{u} ({lo / PRESSURE_UNITS[u]:.3g}-{hi / PRESSURE_UNITS[u]:.3g} bar)" for u in units]
    return (f"the values look like {' or '.join(parts)}" if units else ""), units


class Safety(_Frozen):
    """Pressure and angle limits enforced above and below the backend boundary."""

    burst_pressure_bar: float = Field(6.0, gt=0, le=50, description="actuator burst; paper")
    safety_factor: float = Field(1.8, ge=1.0, le=10, description="burst / allowed maximum")
    max_pressure_bar: float = Field(3.0, gt=0, le=50, description="setpoint clamp, gauge")
    trip_margin_bar: float = Field(0.3, gt=0, le=5, description="vent above max + margin")
    angle_limit_deg: float = Field(75.0, gt=0, le=120, description="joint range; paper")
    angle_margin_deg: float = Field(5.0, ge=0, le=60, description="protective-stop margin")

    @model_validator(mode="after")
    def _below_burst(self) -> Safety:
        allowed = self.burst_pressure_bar / self.safety_factor
        if self.max_pressure_bar >= allowed:
            raise ValueError(
                f"safety.max_pressure_bar={self.max_pressure_bar} must be below "
                f"burst_pressure_bar / safety_factor = {allowed:.3g} bar"
            )
        return self


class PressureLoop(_Frozen):
    """Discrete PID pressure loops (1 kHz), output = valve spool command in [-1, 1]."""

    kp_per_bar: float = Field(4.0, ge=0, le=1e3)
    ki_per_bar_s: float = Field(100.0, ge=0, le=1e5)
    kd_s_per_bar: float = Field(0.0, ge=0, le=10)
    derivative_tau_s: float = Field(0.002, gt=0, le=1)
    output_limit: float = Field(1.0, gt=0, le=1)
    exhaust_gain: float = Field(4.0, gt=0, le=100, description="gain on negative commands")
    fill_ceiling: bool = Field(
        True,
        description="no filling once the pressure predicted ceiling_lead_s ahead reaches "
        "safety.max_pressure_bar, venting above it (softarm.control.pressure_pid)",
    )
    ceiling_lead_s: float = Field(
        0.0022,
        ge=0,
        le=0.05,
        description="the valve's closing time [s]; 2 zeta / omega_n of a second-order spool",
    )


class Lissajous(_Frozen):
    """Decoupling experiment (paper Fig. 3): open-loop sinusoids in (Δp_α, Δp_β)."""

    pbar_bar: float = Field(
        1.05,
        description="fixed p̄ [bar]; paper Fig. 3 caption; default: a quarter into the arm range",
    )
    amplitude_alpha_bar: float = Field(0.35, gt=0, le=2)
    amplitude_beta_bar: float = Field(0.35, gt=0, le=2)
    base_freq_hz: float = Field(0.25, gt=0, le=5, description="α frequency")
    ratio_beta_to_alpha: tuple[int, int] = Field((3, 2), description="f_β / f_α as (num, den)")
    phase_deg: float = Field(90.0, ge=-360, le=360, description="phase of β")
    periods: int = Field(5, ge=2, le=100, description="full Lissajous periods recorded")
    settle_periods: int = Field(1, ge=0, le=20, description="periods discarded first")


class Identification(_Frozen):
    """Stepped-sine identification (paper Sec. IV): design, timing corrections, hold-out check.

    Rates are those of the outer loop (the input is held by a zero-order hold at that rate). The
    measurement delay is a property of the user's motion-capture system (its specification), not
    of the twin: the age of the newest frame at the instant the loop samples it [s].
    """

    pbar_levels_bar: tuple[float, ...] | None = Field(
        None, description="p̄ of the fits [bar]; None: n_levels evenly across arm.pbar_range_bar"
    )
    n_levels: int = Field(5, ge=2, le=20, description="p̄ levels when pbar_levels_bar is None")
    holdout_pbar_bar: float | None = Field(
        1.07,
        description="p̄ of the hold-out measurement [bar]; None: no hold-out; default 0.35 of the "
        "way into arm.pbar_range_bar (between two of the default levels)",
    )
    f_min_hz: float = Field(0.3, gt=0, le=100, description="lowest frequency [Hz]")
    f_max_hz: float = Field(
        10.0,
        gt=0,
        le=500,
        description="highest frequency [Hz]; below the first flexible link mode",
    )
    n_freq: int = Field(20, ge=3, le=200, description="log-spaced frequencies before snapping")
    n_periods: int = Field(10, ge=4, le=200, description="periods per frequency; paper: 10")
    n_discard_min: int = Field(4, ge=0, le=100, description="periods discarded; paper: 4")
    n_decay: float = Field(5.0, ge=0, le=50, description="decay times 1/(ζω_n) to discard")
    measure_periods: int | None = Field(
        6, ge=2, le=1000, description="average at most the last N periods; None: all settled"
    )
    target_amp_deg: float = Field(4.0, gt=0, le=30, description="scheduled angle amplitude")
    pilot_pass: bool = Field(
        True, description="first level: gain-following pilot, then re-measured with its schedule"
    )
    dp_amp_min_bar: float = Field(0.03, gt=0, le=2, description="smallest Δp amplitude [bar]")
    dp_amp_max_bar: float = Field(0.4, gt=0, le=2, description="largest Δp amplitude [bar]")
    dp_amp_start_bar: float = Field(
        0.08, gt=0, le=2, description="first amplitude when no prior model is known [bar]"
    )
    gain_growth: float = Field(
        2.0, ge=1, le=20, description="allowed gain rise between adjacent frequencies (no prior)"
    )
    pressure_margin_bar: float = Field(
        0.1, ge=0, le=5, description="kept below safety.max_pressure_bar [bar]"
    )
    gap_s: float = Field(1.0, ge=0, le=60, description="rest at Δp = 0 before each segment [s]")
    settle_s: float = Field(3.0, ge=0, le=120, description="rest after each p̄ change [s]")
    delay_s: float = Field(
        0.005, ge=0, le=0.5, description="measurement delay (motion-capture spec) [s]"
    )
    transport_delay_s: float | None = Field(
        None,
        ge=0,
        le=5,
        description="input-to-output transport delay of the arm (pneumatic lines, valve dead "
        "time) [s], not the motion-capture latency; None: estimated from the phase. A stated "
        "value also lengthens the settling of each sine by τ",
    )
    zoh_correction: bool = Field(True, description="divide by the ZOH factor at the outer rate")
    max_degree: int = Field(2, ge=0, le=4, description="highest polynomial degree in p̄")
    data_input_hold_hz: float | None = Field(
        None,
        ge=0,
        le=1e5,
        description="recorded data: input hold [Hz] replacing the files' and the inferred one; "
        "0: a continuous input; None: from the file or the data",
    )
    data_latency_s: float | None = Field(
        None,
        ge=0,
        le=1,
        description="recorded data: measurement latency [s] replacing the files' latency_s; "
        "None: the file's, else 0",
    )
    T_fixed_s: float | None = Field(
        None, gt=0, le=10, description="actuator lag T held at this value in every fit [s]"
    )
    T_prior_s: float | None = Field(
        None, gt=0, le=10, description="prior on the actuator lag T [s] (regularises the fit)"
    )
    T_prior_rel_std: float = Field(
        0.5, gt=0, le=10, description="relative standard deviation of the prior on T"
    )

    @model_validator(mode="after")
    def _consistent(self) -> Identification:
        if self.T_fixed_s is not None and self.T_prior_s is not None:
            raise ValueError(
                "experiments.identification: set at most one of T_fixed_s and T_prior_s"
            )
        if self.f_min_hz > self.f_max_hz:
            raise ValueError(
                f"experiments.identification.f_min_hz={self.f_min_hz} must be <= "
                f"f_max_hz={self.f_max_hz}"
            )
        if self.n_periods < self.n_discard_min + 2:
            raise ValueError(
                "experiments.identification.n_periods must be >= n_discard_min + 2 "
                f"(got {self.n_periods} and {self.n_discard_min})"
            )
        if not self.dp_amp_min_bar <= self.dp_amp_max_bar:
            raise ValueError("experiments.identification.dp_amp_min_bar must be <= dp_amp_max_bar")
        if self.pbar_levels_bar is not None and len(set(self.pbar_levels_bar)) < 2:
            raise ValueError(
                "experiments.identification.pbar_levels_bar needs >= 2 distinct values"
            )
        return self


class Control(_Frozen):
    """Gain-scheduled angle controller (paper Sec. V-A); see :mod:`softarm.control.tuning`."""

    crossover_rad_s: float | None = Field(
        None,
        gt=0,
        le=60,
        description="loop crossover ω_c = κ_i η_i(p̄_nom) [rad/s]; None: from phase_margin_deg",
    )
    phase_margin_deg: float = Field(
        50.0,
        gt=0,
        lt=90,
        description="phase margin the crossover is chosen for, with the identified lag and "
        "transport delay (softarm.control.tuning)",
    )
    crossover_max_rad_s: float = Field(
        10.0,
        gt=0,
        le=60,
        description="upper bound of the crossover chosen from the phase margin [rad/s]: what the "
        "serial learning's certificate and the mass schedule tolerate (softarm.control.tuning, "
        "docs/feedback.md)",
    )
    crossover_rule: str = Field(
        "grid_margins",
        pattern="^(phase_margin|grid_margins)$",
        description="how ω_c is chosen when crossover_rad_s is None: phase_margin (the ideal "
        "loop's phase margin, capped by crossover_max_rad_s) or grid_margins (the largest ω_c "
        "whose realised sampled loop keeps grid_phase_margin_deg and grid_gain_margin_db over "
        "the whole (p̄, m) grid; softarm.control.margins)",
    )
    grid_phase_margin_deg: float = Field(
        55.0, gt=0, lt=90, description="grid_margins: least phase margin over the grid [°]"
    )
    grid_gain_margin_db: float = Field(
        6.0, ge=0, le=40, description="grid_margins: least gain margin over the grid [dB]"
    )
    grid_crossover_max_rad_s: float = Field(
        60.0, gt=0.5, le=150, description="grid_margins: upper end of the ω_c search [rad/s]"
    )
    kappa_alpha: float | None = Field(None, gt=0, le=1000, description="κ_α; else ω_c/η_α")
    kappa_beta: float | None = Field(None, gt=0, le=1000, description="κ_β; else ω_c/η_β")
    tau_f_s: float = Field(0.01, ge=0.01, le=1, description="roll-off time constant τ_f [s]")
    dp_limit_bar: float | None = Field(
        None,
        gt=0,
        le=5,
        description="optional per-axis cap |Δp_i| of the controller [bar]; None: the bellows "
        "limit alone (every setpoint ξ(p̄, Δp) ≤ safety.max_pressure_bar − pressure_margin_bar, "
        "softarm.control.dp_region)",
    )
    pressure_margin_bar: float = Field(
        0.0,
        ge=0,
        le=1,
        description="back-off of the controller's output limit below safety.max_pressure_bar "
        "[bar]; 0: the limit is exact at the command's p̄ (same ξ as the setpoints), so the "
        "setpoints reach the safety clamp but never pass it",
    )
    measurement_delay_s: float = Field(
        0.005, ge=0, le=0.5, description="motion-capture latency (margins: rounded up to samples)"
    )
    trial_gain_max_rel: float = Field(
        0.0,
        ge=0,
        le=0.5,
        description="per-trial gain normalisation: the hold over the second half of each "
        "trial's pre-roll, against the earlier trials' holds, scales the change of the output "
        "from then on, the ratio clipped to 1 ± this (softarm.control.trial_gain); 0: off",
    )
    reference_prefilter: str = Field(
        "inverse",
        pattern="^(none|inverse)$",
        description="reference prefilter on the planned set point: none (the paper's feedback) "
        "or inverse (low-order inverse of the nominal closed loop from the identified model, "
        "outside the loop; softarm.control.prefilter, docs/feedback.md)",
    )
    eject_boost: str = Field(
        "none",
        pattern="^(none|grid_margins)$",
        description="loop gain around the ejection (place dwell, (E), release hold): none (the "
        "cycle's crossover throughout) or grid_margins (raised to the largest crossover whose "
        "realised sampled loop keeps eject_phase_margin_deg and eject_gain_margin_db over the "
        "whole (p̄, m) grid; softarm.control.eject_boost, docs/feedback.md)",
    )
    eject_boost_path: str = Field(
        "deviation",
        pattern="^(loop|deviation)$",
        description="eject_boost: what the raised gain acts on: loop (the controller's κ, which "
        "also changes how the loop follows its reference) or deviation (only the deviation of "
        "the measured angle from the nominal loop's prediction, so the learning's model of the "
        "loop holds; softarm.control.eject_boost_imc)",
    )
    eject_phase_margin_deg: float = Field(
        45.0, gt=0, lt=90, description="eject_boost: least phase margin over the grid [°]"
    )
    eject_gain_margin_db: float = Field(
        6.0, ge=0, le=40, description="eject_boost: least gain margin over the grid [dB]"
    )
    eject_crossover_max_rad_s: float = Field(
        30.0, gt=0.5, le=150, description="eject_boost: upper end of the crossover search [rad/s]"
    )
    eject_boost_ramp_s: float = Field(
        0.06,
        gt=0,
        le=1,
        description="eject_boost: duration of each min-jerk gain ramp [s] (up at the end of the "
        "carry, down at the end of the release hold)",
    )


class Tracking(_Frozen):
    """``softarm track``: trajectories, holds and the closed-loop stepped sine."""

    hold_after_s: float = Field(1.4, ge=0, le=30, description="hold after the move [s]")
    settle_s: float = Field(2.0, ge=0, le=30, description="rest before each run [s]")
    sine_amplitude_deg: float = Field(3.0, gt=0, le=20, description="closed-loop sine [deg]")
    sine_periods: int = Field(8, ge=4, le=100, description="periods per frequency")
    sine_discard_periods: int = Field(3, ge=1, le=50, description="settling periods discarded")


class Learning(_Frozen):
    """``softarm learn``: norm-optimal serial ILC weights, certificate set and safety (Sec. V-B)."""

    iterations: int = Field(10, ge=1, le=500, description="learning updates (trials − 1)")
    w_e: float = Field(1.0, ge=0, le=1e6, description="W_e, error weight [1/rad²]")
    w_du: float = Field(
        0.05,
        gt=0,
        le=1e6,
        description="W_Δu, change weight [1/rad²]; 0.05 keeps the β of carry converging "
        "(0.01 diverged slowly from iteration 4 on the twin)",
    )
    w_udot: float = Field(3e-5, ge=0, le=1e6, description="W_u̇, rate weight [s²/rad²]")
    solver: str = Field("dense", pattern="^(dense|structured)$", description="update solver")
    correction_bound_deg: float = Field(60.0, gt=0, le=90, description="clamp |δr| [deg]")
    step_decay_start: int | None = Field(
        5,
        ge=0,
        le=500,
        description="from this iteration on each update of softarm learn and of the pipeline's "
        "phases is a decreasing step n0/(n0 + j - start + 1) toward the norm-optimal correction "
        "(softarm.ilc.driver.step_size; the joint learning's is "
        "pick_and_place.joint_step_decay_start); null: full steps",
    )
    step_decay_trials: float = Field(
        2.0, gt=0, le=500, description="n0 of step_decay_start [iterations]"
    )
    settle_s: float = Field(2.0, ge=0, le=30, description="rest before each trial [s]")
    preroll_s: float = Field(
        1.0, ge=0, le=30, description="feedback hold at the start pose before the task [s]"
    )
    repeats: int = Field(5, ge=2, le=100, description="repeats of the final command (floor)")
    uncertainty_sigmas: float = Field(2.0, ge=0, le=10, description="parameter ±kσ corners")
    mass_max_kg: float = Field(0.3, ge=0, le=5, description="certified load range [0, m]")
    certificate_latency: str = Field(
        "fractional",
        pattern="^(whole_sample|fractional)$",
        description="measurement latency in the certified plant set: whole_sample (0 and 1 "
        "more sample) or fractional (control.measurement_delay_s × {0, 1, 2}, discretised "
        "exactly; softarm.tasks.learning.certificate_delays, docs/feedback.md)",
    )
    pick_hold_after_s: float = Field(1.0, ge=0, le=30, description="hold after the pick [s]")
    constraints: bool = Field(
        False,
        description="constrained update: bellows pressure ≤ safety.max_pressure_bar, "
        "|Δp| ≤ control.dp_limit_bar (when set) and the valve rate, as a QP "
        "(softarm.ilc.constrained)",
    )
    valve_rate_bar_s: float = Field(
        4.0, ge=0, le=1000, description="venting limit of a bellows pressure [bar/s]; 0: none"
    )
    valve_fill_rate_bar_s: float = Field(
        8.0, gt=0, le=1000, description="filling limit of a bellows pressure [bar/s]"
    )
    constraint_margin_bar: float = Field(
        0.05, ge=0, le=1, description="back-off from the pressure and Δp limits [bar]"
    )
    constraint_gain_rel: float = Field(
        0.0,
        ge=0,
        le=0.5,
        description="with control.trial_gain_max_rel: the normalisation factors |ρ − 1| up to "
        "which the constrained update's limits hold for the normalised command (at most the "
        "clip; 0: the plan's factor 1, the setpoint clamp holds the rest)",
    )
    constraint_relinearise: int = Field(
        0,
        ge=0,
        le=20,
        description="passes rebuilding the valve-rate rows about the predicted actuation's "
        "pieces of ξ (the lowest bellows' hand-over of the next trial) until they stop "
        "changing; 0: trial j's pieces (softarm.ilc.constrained)",
    )
    robust_du_max_factor: float = Field(
        64.0, ge=1, le=1e4, description="raise W_Δu up to this until the certificate is monotone"
    )
    qp_solver: str = Field(
        "workset",
        pattern="^(piqp|clarabel|osqp|workset)$",
        description="solver of the constrained update (workset: docs/constrained_ilc.md)",
    )
    w_e_speed_emphasis: float = Field(
        1.0,
        ge=1,
        le=1000,
        description="W_e raised to this factor where the set point moves fastest "
        "(softarm.tasks.speed_weights; 1: off, the scalar w_e)",
    )
    w_e_speed_power: float = Field(
        4.0, gt=0, le=20, description="exponent q of the relative set-point speed in that weight"
    )
    lifted_model_update: str = Field(
        "none",
        pattern="^(none|broyden)$",
        description="correct the lifted model from each pair of trials (causal Broyden, "
        "softarm.ilc.broyden); none: the identified model only",
    )
    lifted_model_damping: float = Field(
        0.5, gt=0, le=1, description="Broyden damping γ (1: the secant met exactly)"
    )
    lifted_model_noise_deg: float = Field(
        0.25,
        gt=0,
        le=10,
        description="per-sample non-repetitive σ of the angle for the Broyden noise gate [deg] "
        "(the spread of the repeats; 0.24° α on the default return)",
    )
    lifted_model_snr: float = Field(
        3.0, ge=0, le=100, description="Broyden gate: predicted change / noise at least this"
    )
    lifted_model_row_floor: float = Field(
        0.1, gt=0, le=1, description="Broyden row floor μ (a row's step at least μ‖Δu‖²)"
    )


class MassEstimation(_Frozen):
    """Online load-mass estimation (:mod:`softarm.control.mass_estimator`, docs/mass_estimation.md).

    Runs on every cycle trial (its estimate is logged); it schedules the controller only when
    the mass is unknown (``pick_and_place.object_mass_prior_kg`` set).
    """

    filter_hz: float = Field(
        4.0, gt=0.1, le=10, description="corner f of the regressor filter λ²/(s+λ)², λ = 2πf"
    )
    holdoff_s: float = Field(
        0.04,
        ge=0,
        le=2,
        description="after the seal: no update, and the load indicator uncertain (1/2) [s]",
    )
    torque_noise_nm: float = Field(
        0.01, gt=0, le=1, description="σ of the filtered torque residual [N·m]"
    )
    model_rel_error: float = Field(
        0.05, ge=0, le=1, description="relative error of each modelled torque term (k θ, d θ̇, η Δp)"
    )
    process_std_kg: float = Field(
        0.003, ge=0, le=1, description="random-walk σ of m per √s [kg/√s]"
    )
    excitation_min: float = Field(
        1.0, ge=0, le=1e6, description="PE gate: mean φ²/σ² over the window [1/kg² per sample]"
    )
    gate_window_s: float = Field(0.2, gt=0, le=5, description="PE gate window [s]")
    rate_limit_kg_s: float = Field(
        20.0, gt=0, le=100, description="max dm/dt of the scheduled load going up [kg/s]"
    )
    rate_down_kg_s: float = Field(
        1.0, gt=0, le=100, description="max -dm/dt of the scheduled load going down [kg/s]"
    )
    calibration_pairs_max: int = Field(
        200, ge=1, le=1000, description="most pairs of calibration holds per p̄ level"
    )
    calibration_stderr_rel: float = Field(
        0.005,
        gt=0,
        le=1,
        description="pairs until the gain's standard error is this fraction of it",
    )
    gain_tare: bool = Field(
        True,
        description="per-trial tare of the actuation gain from the α balance at the pick "
        "(needs a mass calibration with the α balance; docs/mass_estimation.md)",
    )


class Elongation(_Frozen):
    """Elongation feedback during the pick (:mod:`softarm.control.elongation`, docs/elongation.md).

    ``mode = "feedback"`` closes a PI loop from the measured radius R onto p̄ over the approach
    and the dwell; with ``"feedforward"`` (or a backend that does not measure R) the pick is the
    paper's p̄ ramp.
    """

    mode: Literal["feedforward", "feedback"] = Field(
        "feedforward", description="feedforward: the paper's p̄ ramp; feedback: R closed on p̄"
    )
    ki: float = Field(0.2, gt=0, lt=1, description="integral gain per 50 Hz step (stable < 0.62)")
    kp: float = Field(0.2, ge=0, le=2, description="proportional gain (dimensionless)")
    max_raise_bar: float = Field(
        0.2, ge=0, le=2, description="p̄ may rise this far above the arm's p̄ range [bar]"
    )


class PickAndPlace(_Frozen):
    """``softarm pick-and-place``: the cycle of paper Sec. VI-B, its learning and the trials.

    Durations [s] are multiples of the outer period (after ``time_scale``, which multiplies every
    motion and dwell duration, not the ejection pulse; the pick's ramps and dwell by at least
    ``pick_min_scale`` where the period allows, :func:`softarm.tasks.cycle.cycle_timing`). The
    cycle is (I) pick: ``pick_hold_s``, p̄ ramp up ``pick_ramp_s`` (vacuum on, the assumed load
    ramps 0 → m with it), ``pick_dwell_s``, p̄ ramp down ``pick_ramp_s``; (II) carry ``carry_s``
    with the β lift; ``place_dwell_s``; (E) ejection ``eject_s`` (load m → 0);
    ``release_hold_s``; (III) return ``return_s``; a hold up to ``cycle_s``. The defaults give
    the paper's 2.78 s.
    """

    pick_alpha_deg: float = Field(-30.0, ge=-60, le=60, description="pick location α")
    pick_beta_deg: float = Field(0.0, ge=-60, le=60, description="pick location β")
    place_alpha_deg: float = Field(30.0, ge=-60, le=60, description="box location α")
    place_beta_deg: float = Field(0.0, ge=-60, le=60, description="box location β")
    object_mass_kg: float | None = Field(
        None, ge=0, le=1, description="weighed object mass [kg]; None: arm.load_mass_kg"
    )
    object_mass_prior_kg: tuple[float, float] | None = Field(
        None,
        description="unknown object: the range [lo, hi] kg it lies in; the mass is estimated "
        "online and object_mass_kg must be unset",
    )
    mass_estimation: MassEstimation = MassEstimation()
    elongation: Elongation = Elongation()
    eject_adapt: bool = Field(
        True, description="schedule the release pose on the believed mass (tasks.eject_schedule)"
    )
    eject_impulse_ns: float = Field(
        0.02, gt=0, le=1, description="ejector's impulse on the object, calibrated [N·s]"
    )
    eject_impulse_spread_rel: float = Field(
        0.25, ge=0, le=1, description="its trial-to-trial spread (1σ, relative)"
    )
    box_drop_m: float = Field(0.08, gt=0, le=2, description="box opening below the place pose [m]")
    box_clearance_m: float = Field(
        0.01, ge=0, le=0.5, description="object above the box rim when tilted down [m]"
    )
    box_halfwidth_m: float | None = Field(
        0.05,
        gt=0,
        le=1,
        description="half-width of the box's square opening [m]: a light object's release pose "
        "may tilt below the rim bound while the object lies inside the opening "
        "(tasks.eject_schedule); null: unknown, the rim bound everywhere",
    )
    object_half_size_m: float = Field(
        0.02, gt=0, le=0.5, description="object's extent below the cup (half a 40 mm cube) [m]"
    )
    eject_landing_target_m: float = Field(
        0.02, gt=0, le=0.5, description="predicted worst landing offset the release pose keeps [m]"
    )
    eject_max_dalpha_deg: float = Field(
        4.0, ge=0, le=20, description="largest α shift of the release pose [deg]"
    )
    eject_residual_from_trials: bool = Field(
        True,
        description="an unknown object: each trial's measured landing residual refines the "
        "learnt r(m̂) for the trials after it (tasks.eject_landing.UpdatedLandingResidual)",
    )
    eject_swing_min_s: float | None = Field(
        None,
        gt=0,
        le=1,
        description="shortest downward β swing through the release, for an object too light "
        "for any static release pose (tasks.eject_swing) [s], e.g. 0.1; null (default): static "
        "poses only (the swing is experimental: docs/mass_estimation.md)",
    )
    pick_hold_s: float = Field(0.1, ge=0, le=5, description="hold before the approach")
    pick_ramp_s: float = Field(0.4, gt=0, le=5, description="p̄ ramp up (and down) time")
    approach_pbar_bar: float | None = Field(
        None,
        gt=0,
        le=5,
        description="p̄ at the top of the axial approach [bar], inside the p̄ range; None: the "
        "range's top (the paper: 1.2 bar). Lets a model identified over a wider range (for a "
        "stiffness path) keep the pick's elongation",
    )
    pick_dwell_s: float = Field(0.12, ge=0, le=5, description="dwell at the top of the ramp")
    carry_s: float = Field(0.6, gt=0, le=5, description="phase II transition; paper 0.6 s")
    lift_deg: float = Field(
        12.0, ge=0, le=30, description="β lift clearing the tray (rim 5° within ±4°…12° in α)"
    )
    lift_peak: float = Field(0.3, ge=0.2, le=0.8, description="where the lift peaks (τ)")
    place_dwell_s: float = Field(0.14, ge=0, le=5, description="settle at the box before (E)")
    eject_s: float = Field(0.06, gt=0, le=0.2, description="ejection pulse (capped) [s]")
    release_hold_s: float = Field(0.14, ge=0, le=5, description="hold after (E)")
    return_s: float = Field(0.3, gt=0, le=5, description="phase III transition; paper 0.3 s")
    cycle_s: float = Field(2.78, gt=0, le=60, description="cycle period; paper 2.78 s")
    time_scale: float = Field(1.0, gt=0.2, le=3, description="scales every duration but (E)")
    pick_min_scale: float = Field(
        1.0,
        gt=0.2,
        le=1,
        description="the pick's p̄ ramps and seal dwell are scaled by at least this (never "
        "above 1, never below time_scale): a shorter cycle gives them the final hold's slack "
        "first (slower contact, longer seal); time_scale: the pick scaled as every phase",
    )
    seam_blend_samples: int = Field(5, ge=0, le=50, description="raised-cosine seam width")
    joint_iterations: int = Field(33, ge=0, le=500, description="joint learning; paper 33")
    converged_rel: float = Field(
        0.0, ge=0, le=0.5, description="stop joint learning when RMS improves less (0: never)"
    )
    trials: int = Field(50, ge=0, le=100000, description="consecutive trials after learning")
    iteration0_trials: int = Field(20, ge=0, le=10000, description="trials without learning")
    trial_signals: bool = Field(
        False,
        description="write each trial's signals to KIND/signals/trial_NNNN.h5 (always in real "
        "time: they hold the per-step link timing)",
    )
    settle_s: float = Field(0.5, ge=0, le=30, description="open-loop rest between cycles")
    preroll_s: float = Field(1.0, ge=0, le=30, description="feedback hold before each cycle")
    mass_schedule: str = Field(
        "measured", pattern="^(measured|planned)$", description="grip from vacuum, or the plan"
    )
    grip_on_bar: float = Field(-0.2, ge=-1, le=0, description="vacuum below which: gripped")
    grip_off_bar: float = Field(-0.1, ge=-1, le=0, description="vacuum above which: released")
    seal_lift_deg: float = Field(
        1.5,
        ge=0,
        le=10,
        description="unknown mass: β lift from the measured seal, eased out over the carry [deg]",
    )
    seal_lift_s: float = Field(0.04, gt=0, le=1, description="rise time of the seal lift [s]")
    seal_search_mm: float = Field(
        3.0,
        ge=0,
        le=20,
        description="lateral radius of the seal search [mm]: no seal measured by the top of the "
        "approach, the set point circles the pick pose while the cup presses "
        "(softarm.tasks.seal_search); 0: none",
    )
    seal_search_s: float = Field(
        0.2, ge=0.08, le=2, description="one revolution of the seal search [s]"
    )
    seal_on_bar: float = Field(
        -0.12,
        ge=-1,
        le=0,
        description="vacuum below which the load hangs on the cup for the mass estimate and its "
        "schedule (grip_on_bar <= seal_on_bar < grip_off_bar: the seal a sample before the grip)",
    )
    grip_ramp_s: float = Field(0.1, gt=0, le=2, description="scheduled m ramps 0 → m over this")
    grip_timeout_s: float = Field(
        0.1,
        ge=0,
        le=2,
        description="grip must be measured by the end of the dwell + this [s], or by the end of "
        "the retract if later (a grip during the retract is late, not missed)",
    )
    correction_bound_deg: float = Field(90.0, gt=0, le=120, description="joint clamp |δr|")
    joint_best_growth_limit: float | None = Field(
        None,
        gt=1,
        le=100,
        description="joint learning: an error norm above this × the best counts as worse "
        "(two in a row: back to the best, W_Δu × 4); null (default): only against the last",
    )
    joint_step_decay_start: int | None = Field(
        5,
        ge=0,
        le=500,
        description="joint learning: from this iteration on each update is a decreasing step "
        "n0/(n0 + j - start + 1) toward the norm-optimal correction "
        "(softarm.ilc.driver.step_size), "
        "averaging out the non-repetitive error (docs/feedback.md); null: full steps",
    )
    joint_step_decay_trials: float = Field(
        2.0, gt=0, le=500, description="n0 of joint_step_decay_start [iterations]"
    )
    joint_keep: Literal["auto", "best", "best_landing", "last_landing", "mean_last_half"] = Field(
        "auto",
        description="correction the trials use after joint learning: 'best' (the driver's "
        "lowest error norm), 'best_landing' (the lowest error norm among the iterations whose "
        "measured landing is within eject_landing_target_m, tasks.keep_landing), "
        "'last_landing' (the last judged iteration whose measured landing is within the "
        "target), 'mean_last_half' (the mean of the valid corrections of the last half, "
        "tasks.pick_and_place_run.mean_good_correction), 'auto' (the mean with an object of "
        "unknown mass, otherwise last_landing with joint_step_decay_start and best_landing "
        "without)",
    )
    seal_weight: float = Field(
        10.0, ge=1, le=1e4, description="W_e, W_Δu factor over approach + adhere (the seal)"
    )
    stiffness_path_bar: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="planned p̄ offsets [bar] of the carry, ejection and return basis functions "
        "(softarm.control.stiffness_path), each in [0, p̄_hi − p̄_lo]; (0, 0, 0) (default): p̄ "
        "stays at p̄_lo outside the pick",
    )
    return_bar_candidates: tuple[float, ...] | None = Field(
        None,
        description="return coefficients of stiffness_path_bar [bar] to try: stage return_path "
        "learns the return alone with each and keeps the lowest measured score (the median "
        "over the repeats) "
        "(softarm.pipeline.return_path); None: stiffness_path_bar as given",
    )
    return_score_weights_deg: tuple[float, float] = Field(
        (1.5, 1.0),
        description="(α, β) [deg] dividing the learnt return's max errors in return_path's score",
    )
    return_choice_significance: float = Field(
        0.05,
        ge=0,
        lt=1,
        description="return_path keeps the largest candidate whose repeats are not worse than "
        "the lowest score's at this level (one-sided Mann-Whitney U); 0: the lowest score alone",
    )
    return_stiffness_shape: Literal["hat", "rise_hold"] = Field(
        "hat",
        description="shape of stiffness_path_bar's return offset: 'hat' (rises to the middle of "
        "the return, back to 0 at its end) or 'rise_hold' (held to the end of the return, back "
        "to 0 over the return hold: the swing's Δp reversal partly by filling; "
        "softarm.control.stiffness_path, docs/constrained_ilc.md)",
    )
    release_ff: bool = Field(
        True,
        description="remove the load's gravity feedforward and schedule in step with the release "
        "(control.release_ff; docs/feedback.md)",
    )
    release_load: Literal["believed", "measured"] = Field(
        "measured",
        description="load the release feedforward removes with a known object: 'believed' "
        "(pick_and_place.object_mass_kg) or 'measured' (the believed one plus the deviation "
        "the arm is measured to hold before the release, the offset learnt over the joint "
        "learning; control.release_load); an object of unknown mass always removes its estimate",
    )
    release_delay_s: float = Field(
        0.003,
        ge=-0.02,
        le=0.04,
        description="belief of the effective release delay after the ejection command [s], "
        "relative to the identified pressure response; the joint learning refines it "
        "(control.release_timing)",
    )

    @model_validator(mode="after")
    def _seal(self) -> Self:
        if not self.grip_on_bar <= self.seal_on_bar < self.grip_off_bar:
            raise ValueError(
                f"seal_on_bar must lie in [grip_on_bar, grip_off_bar) = [{self.grip_on_bar:g}, "
                f"{self.grip_off_bar:g}) bar, got {self.seal_on_bar:g}"
            )
        return self

    @model_validator(mode="after")
    def _return_candidates(self) -> Self:
        c = self.return_bar_candidates
        if c is not None and (not c or any(not (math.isfinite(v) and 0 <= v <= 5) for v in c)):
            raise ValueError(
                f"return_bar_candidates must be one or more values in [0, 5] bar, got {c}"
            )
        w = self.return_score_weights_deg
        if not all(math.isfinite(v) and v > 0 for v in w):
            raise ValueError(f"return_score_weights_deg must be two values > 0 deg, got {w}")
        return self

    @model_validator(mode="after")
    def _stiffness_path(self) -> Self:
        bad = [v for v in self.stiffness_path_bar if not (math.isfinite(v) and 0.0 <= v <= 5.0)]
        if bad:
            raise ValueError(f"stiffness_path_bar: each offset must be in [0, 5] bar, got {bad[0]}")
        return self

    @model_validator(mode="after")
    def _prior(self) -> Self:
        r = self.object_mass_prior_kg
        if r is None:
            return self
        if not 0.0 < r[0] <= r[1] <= 1.0:
            raise ValueError(f"object_mass_prior_kg must satisfy 0 < lo <= hi <= 1 kg, got {r}")
        if self.object_mass_kg is not None:
            raise ValueError(
                "object_mass_prior_kg and object_mass_kg are exclusive: a known mass or a range"
            )
        return self


class Experiments(_Frozen):
    lissajous: Lissajous = Lissajous()
    identification: Identification = Identification()
    tracking: Tracking = Tracking()


class StackSections(_Frozen):
    """The sections of a configuration file the stack reads (everything but ``twin:``).

    Base of :class:`StackConfig` and of the simulation's file-level configuration
    (:class:`softarm.simconfig.SimConfig`), so both validate the same sections the same way.
    The cross-field checks here catch before any experiment what would otherwise fail after it.
    """

    timing: Timing = Timing()
    arm: Arm = Arm()
    safety: Safety = Safety()
    pressure_loop: PressureLoop = PressureLoop()
    control: Control = Control()
    experiments: Experiments = Experiments()
    learning: Learning = Learning()
    pick_and_place: PickAndPlace = PickAndPlace()
    net: Net = Net()

    @model_validator(mode="before")
    @classmethod
    def _from_arm_range(cls, data: Any) -> Any:
        """Unset p̄ values of the experiments follow a stated ``arm.pbar_range_bar``: the
        Lissajous p̄ a quarter into the range and the hold-out 0.35 into it (1.05 and 1.07 bar for
        the paper's 1.0–1.2 bar, the field defaults)."""
        arm = data.get("arm") if isinstance(data, dict) else None
        rng = arm.get("pbar_range_bar") if isinstance(arm, dict) else None
        try:
            lo, hi = (float(v) for v in rng)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            return data  # no range stated (or a bad one, reported by the field's validation)
        exp = data.get("experiments", {})
        if not isinstance(exp, dict):
            return data
        lis, ident = exp.get("lissajous", {}), exp.get("identification", {})
        if not (isinstance(lis, dict) and isinstance(ident, dict)):
            return data
        lis = {"pbar_bar": round(lo + 0.25 * (hi - lo), 9), **lis}
        ident = {"holdout_pbar_bar": round(lo + 0.35 * (hi - lo), 9), **ident}
        return {**data, "experiments": {**exp, "lissajous": lis, "identification": ident}}

    @model_validator(mode="after")
    def _cross(self) -> Self:
        lo, hi = self.arm.pbar_range_bar
        p = self.experiments.lissajous.pbar_bar
        if not lo <= p <= hi:
            raise ValueError(
                f"experiments.lissajous.pbar_bar={p} outside arm.pbar_range_bar [{lo}, {hi}] bar"
            )
        _check_identification_levels(self.experiments.identification, (lo, hi))
        _check_output_room(self)
        _check_constrained_placement(self)
        if self.control.eject_boost != "none" and self.pick_and_place.mass_schedule != "measured":
            raise ValueError(
                f"control.eject_boost={self.control.eject_boost!r} needs "
                "pick_and_place.mass_schedule='measured' (the boost acts in the grip-scheduled "
                f"policy), got {self.pick_and_place.mass_schedule!r}"
            )
        return self


def _check_output_room(cfg: StackSections) -> None:
    """The controller's output limit (softarm.control.dp_region) is not empty at the top of
    ``arm.pbar_range_bar``: with Δp = 0 the highest bellows is p̄ · max n / min n (n the
    placement's balance pattern; p̄ for the paper's), which must stay below
    ``safety.max_pressure_bar − control.pressure_margin_bar``."""
    angles = cfg.arm.bellows_angles_deg
    n = balance_weights(lever_directions(angles))
    ratio = float(n.max() / n.min())
    hi = cfg.arm.pbar_range_bar[1]
    top = hi * ratio
    limit, margin = cfg.safety.max_pressure_bar, cfg.control.pressure_margin_bar
    room = limit - margin
    if top < room:
        return
    where = (
        f"safety.max_pressure_bar − control.pressure_margin_bar = {limit:g} − {margin:g} = "
        f"{room:.3g} bar"
    )
    if ratio < 1 + 1e-9:
        raise ValueError(
            f"arm.pbar_range_bar: at its top ({hi:g} bar) the bellows need {top:.3g} bar with "
            f"Δp = 0, not below {where}; lower the top of arm.pbar_range_bar "
            f"below {room:.3g} bar"
        )
    pattern = ", ".join(f"{v:.3g}" for v in n)
    raise ValueError(
        f"arm.bellows_angles_deg: the placement {list(angles)} balances with the bellows "
        f"pressures p̄·n/min(n), n = ({pattern}), so at the top of arm.pbar_range_bar (p̄ = "
        f"{hi:g} bar) bellows {'ABC'[int(n.argmax())]} needs {top:.3g} bar with Δp = 0, not "
        f"below {where}; lower the top of arm.pbar_range_bar below {room / ratio:.3g} bar or "
        f"space the bellows more evenly (max n / min n is {ratio:.3g} here; p̄ = {hi:g} bar needs "
        f"it below {room / hi:.3g})"
    )


def _check_constrained_placement(cfg: StackSections) -> None:
    """``learning.constraints`` only with the paper's bellows placement: the constrained
    update's pressure and rate rows (:mod:`softarm.ilc.constrained_rows`) are the pieces of the
    paper's ξ (eqs. 3-7), not yet those of another ``arm.bellows_angles_deg`` (where
    p_X − p̄ also depends on p̄); refused rather than limiting the wrong pressures."""
    angles = tuple(float(a) for a in cfg.arm.bellows_angles_deg)
    if cfg.learning.constraints and angles != PAPER_ANGLES_DEG:
        raise ValueError(
            f"learning.constraints=true needs the paper's arm.bellows_angles_deg "
            f"{list(PAPER_ANGLES_DEG)}, got {list(angles)}: the constrained update's bellows "
            "rows (softarm.ilc.constrained_rows) are the paper's ξ only"
        )


def _check_identification_levels(ident: Identification, pbar_range: tuple[float, float]) -> None:
    """The fitted p̄ levels and the hold-out lie inside ``arm.pbar_range_bar`` (and the hold-out
    inside the fitted levels' span, the range the identified model covers)."""
    lo, hi = pbar_range
    name = "experiments.identification"
    if ident.pbar_levels_bar is not None:
        bad = [p for p in ident.pbar_levels_bar if not lo <= p <= hi]
        if bad:
            raise ValueError(
                f"{name}.pbar_levels_bar: {bad[0]} outside arm.pbar_range_bar [{lo}, {hi}] bar"
            )
        lo, hi = min(ident.pbar_levels_bar), max(ident.pbar_levels_bar)
    hp = ident.holdout_pbar_bar
    if hp is not None and not lo <= hp <= hi:
        span = "arm.pbar_range_bar" if ident.pbar_levels_bar is None else "pbar_levels_bar span"
        raise ValueError(f"{name}.holdout_pbar_bar={hp} outside {span} [{lo}, {hi}] bar")


class StackConfig(StackSections):
    """The stack's whole configuration: what the controller, learning, tasks and experiments may
    read. It holds nothing of the simulated arm (no ``twin`` section); the simulation's
    configuration (:mod:`softarm.simconfig`) hands it out with ``SimConfig.stack()``.
    """


def _constraint_text(model: type[BaseModel], loc: tuple[Any, ...]) -> str:
    """Describe the allowed range of the field at ``loc`` from its pydantic constraints."""
    cls: Any = model
    info = None
    for part in loc:
        fields = getattr(cls, "model_fields", None)
        if not isinstance(part, str) or fields is None or part not in fields:
            return ""
        info = fields[part]
        cls = info.annotation
    if info is None:
        return ""
    lo = hi = None
    lo_open = hi_open = False
    for m in info.metadata:
        for name, attr in (("gt", True), ("ge", False)):
            if getattr(m, name, None) is not None:
                lo, lo_open = getattr(m, name), attr
        for name, attr in (("lt", True), ("le", False)):
            if getattr(m, name, None) is not None:
                hi, hi_open = getattr(m, name), attr
    if lo is None and hi is None:
        return ""
    left = ("(" if lo_open else "[") + ("-inf" if lo is None else f"{lo:g}")
    right = ("inf" if hi is None else f"{hi:g}") + (")" if hi_open else "]")
    return f" (allowed range {left}, {right})"


def format_validation_error(err: ValidationError, model: type[BaseModel]) -> str:
    """Turn a pydantic error into lines ``field.path: message (allowed range …)``."""
    lines: list[str] = []
    for e in err.errors():
        loc = tuple(e["loc"])
        path = ".".join(str(p) for p in loc) or "<root>"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"].startswith(("greater", "less")):
            msg = f"{msg}, got {e.get('input')!r}{_constraint_text(model, loc)}"
        elif e["type"] == "missing" and loc and isinstance(loc[-1], int):
            path, msg = _tuple_length_text(model, loc[:-1], e.get("input"))
        elif e["type"] == "value_error":
            # our validators' messages start with the field they name: no "<root>: Value error,"
            # the validators' messages name their field: "F: …" stands alone, and a message on
            # the whole config ("F=… outside …") goes under F's section instead of "<root>"
            msg = msg.removeprefix("Value error, ")
            named = _FIELD_FIRST.match(msg)
            if named and named.group(1).startswith(".".join(map(str, loc))):
                if named.group(2) == ":":
                    path, msg = named.group(1), msg[named.end() :].lstrip()
                elif not loc:
                    path = named.group(1).split(".")[0]
        line = f"{path}: {msg}"
        if line not in lines:
            lines.append(line)
    return "; ".join(lines)


_FIELD_FIRST = re.compile(r"([a-z_]+(?:\.[a-z_0-9]+)+)([=: ])")


def _tuple_length_text(model: type[BaseModel], loc: tuple[Any, ...], given: Any) -> tuple[str, str]:
    """``(path, "three angles needed (…description…), got 2: [0, 120]")`` for a fixed-length
    tuple field given too few values (pydantic says ``path.2: Field required``)."""
    path = ".".join(str(p) for p in loc)
    cls: Any = model
    info = None
    for part in loc:
        fields = getattr(cls, "model_fields", None)
        if not isinstance(part, str) or fields is None or part not in fields:
            return path, f"too few values, got {given!r}"
        info = fields[part]
        cls = info.annotation
    args = [a for a in typing.get_args(cls) if a is not Ellipsis]
    count = len(args) if typing.get_origin(cls) is tuple else 0
    if info is None or not count:
        return path, f"too few values, got {given!r}"
    word = {2: "two", 3: "three"}.get(count, str(count))
    noun = "angles" if "angle" in str(loc[-1]) else "values"
    what = f" ({info.description})" if info.description else ""
    got = len(given) if isinstance(given, list | tuple) else given
    return path, f"{word} {noun} needed{what}, got {got}: {given!r}"


def _set_dotted(tree: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    if not all(parts):
        raise ConfigError(f"--set {key!r}: empty key segment")
    node = tree
    for p in parts[:-1]:
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ConfigError(f"--set {key!r}: {p!r} is not a section")
        node = child
    node[parts[-1]] = value


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """Parse ``key=value`` strings into a nested dict (values parsed as strict YAML scalars/lists).

    The value is read by :func:`softarm.fileload.parse_yaml`: YAML 1.2 numbers, so ``1_0`` is an
    error rather than 10, duplicate keys and deep nesting are errors.
    """
    tree: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        try:
            value = fileload.parse_yaml(raw, "--set") if raw.strip() else ""
        except fileload.FileLoadError as exc:
            raise ConfigError(
                f"--set {key}: cannot parse value {raw!r:.60}: {exc.detail}"
            ) from None
        _set_dotted(tree, key.strip(), value)
    return tree


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def read_config_file(path: Path) -> dict[str, Any]:
    """Read a YAML or TOML file into a dict, with one-line errors naming the file.

    Strict reading by :func:`softarm.fileload.load_file` (UTF-8 with or without BOM, size and
    nesting limits, duplicate YAML keys and YAML-1.1-only numbers such as ``1_0`` are errors).
    """
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = fileload.load_file(path, ("yaml", "toml"))
    except fileload.FileLoadError as exc:
        raise ConfigError(f"config file {exc.where}: cannot parse: {exc.detail}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: top level must be a mapping")
    return data


def validate_config(model: type[M], data: dict[str, Any]) -> M:
    """Validate a config dict into a frozen ``model`` (errors as :class:`ConfigError`)."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, model)) from None


def load_config_as(
    model: type[M],
    path: Path | None = None,
    overrides: list[str] | None = None,
    other_sections: tuple[str, ...] = (),
) -> M:
    """Load the config file (optional), apply ``--set`` overrides, validate into ``model``.

    ``other_sections`` are top-level sections of another tree sharing the file; they are dropped
    unread (the stack reading a simulation's ``config.yaml`` skips its ``twin`` section).
    """
    data = read_config_file(path) if path is not None else {}
    if overrides:
        data = _merge(data, parse_overrides(overrides))
    data = {k: v for k, v in data.items() if k not in other_sections}
    return validate_config(model, data)


def load_stack_config(
    path: Path | None = None,
    overrides: list[str] | None = None,
    other_sections: tuple[str, ...] = (),
) -> StackConfig:
    """A :class:`StackConfig` from a file of the stack's sections (e.g. for hardware); the
    sections named in ``other_sections`` (e.g. ``("twin",)``) are skipped unread."""
    return load_config_as(StackConfig, path, overrides, other_sections)


def config_to_dict(cfg: BaseModel) -> dict[str, Any]:
    """The resolved configuration as plain data (saved in every run directory)."""
    return cfg.model_dump(mode="json")
