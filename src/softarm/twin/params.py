"""Parameter sheet of the simulated arm (the twin): every number, its unit and its source.

Sources: "paper" is Zughaibi, Hofer, D'Andrea, *A Fast and Reliable Pick-and-Place Application
with a Spherical Soft Robotic Arm* (the specification); "estimate" marks an engineering estimate
from the arm's geometry or typical component datasheets, to be replaced by measured values.
Only the twin reads these numbers; the control stack never does (it uses the identified model).

Units: SI, except that pressures in this sheet are in bar (gauge unless stated), frequencies in
Hz and angles in degrees where the field name says so.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

from softarm.arm_spec import PAPER_ANGLES_DEG, check_geometry_keys
from softarm.twin.faults import FaultSpec


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Mechanics(_Frozen):
    """Spherical link with an axial degree of freedom."""

    link_mass_kg: float = Field(0.2, gt=0, le=5, description="M, movable link [kg]; paper Sec. II")
    radius_m: float = Field(
        0.3479, gt=0.05, le=2.0, description="R0 at p̄ = 1.0 bar [m]; paper Fig. 9 caption"
    )
    axial_gain_m_per_bar: float = Field(
        0.030,
        ge=0,
        le=0.2,
        description="rest-length growth with the lower pressure bound p̄ [m/bar]; paper Fig. 9 "
        "(347.9 mm -> 353.9 mm for p̄ 1.0 -> 1.2 bar)",
    )
    axial_ref_pressure_bar: float = Field(
        1.0, ge=0, le=3, description="p̄ at which R = R0 [bar]; paper Fig. 9"
    )
    axial_freq_hz: float = Field(
        15.0, gt=0, le=200, description="axial slide natural frequency [Hz]; estimate"
    )
    axial_zeta: float = Field(0.3, ge=0, le=5, description="axial slide damping ratio; estimate")
    gravity_m_s2: float = Field(9.81, ge=0, le=20, description="g [m/s²]")
    joint_limit_deg: float = Field(75.0, gt=10, le=120, description="joint range; paper Sec. II")
    limit_stiffness_nm_rad: float = Field(
        100.0, ge=0, le=1e4, description="one-sided spring past the joint limit; estimate"
    )
    limit_damping_nms_rad: float = Field(
        1.0, ge=0, le=100, description="damping of the limit spring; estimate"
    )
    bellows_angles_deg: tuple[float, float, float] = Field(
        PAPER_ANGLES_DEG,
        description="φ_A, φ_B, φ_C of the bellows around the joint axis [deg] "
        "(softarm.arm_spec); paper Fig. 2: 0, 120, 240",
    )
    orientation: str | tuple[float, float, float] = Field(
        "upright",
        description="gravity direction in the base frame: upright (paper), hanging, lying, "
        "pointing_down, pointing_up, or a vector [x, y, z] (softarm.arm_spec)",
    )

    @model_validator(mode="after")
    def _geometry(self) -> Mechanics:
        check_geometry_keys(self.bellows_angles_deg, self.orientation, "twin.mechanics")
        return self


class Joint(_Frozen):
    """Silicone joint: stiffness, damping and viscoelasticity (per axis)."""

    stiffness_base_nm_rad: float = Field(
        1.0, ge=0, le=1e3, description="k_m in k = k_m + κ·p_mean [N·m/rad]; estimate"
    )
    stiffness_per_bar_nm_rad: float = Field(
        9.0,
        ge=0,
        le=1e3,
        description="κ [N·m/rad per bar of mean gauge pressure]; estimate: k(1.0 bar) = 10, "
        "+18 % at 1.2 bar (resonance 6.5 Hz unloaded, 2.9 Hz loaded)",
    )
    cubic_stiffening: float = Field(
        0.3, ge=0, le=5, description="extra stiffness fraction at the joint limit; estimate"
    )
    damping_nms_rad: float = Field(0.1, ge=0, le=100, description="d [N·m·s/rad]; estimate")
    prony_fractions: tuple[float, ...] = Field(
        (0.15, 0.07), description="Prony branch stiffness k_j / k(1.0 bar); estimate"
    )
    prony_taus_s: tuple[float, ...] = Field(
        (0.2, 5.0), description="Prony branch relaxation times τ_j [s]; estimate"
    )
    flex_freq_hz: float = Field(
        20.0,
        gt=0,
        le=200,
        description="first flexible link mode, unloaded [Hz]; estimate (8-20 Hz). The motion "
        "capture sees the tip, i.e. the link angle times the mode's transmissibility "
        "1/(1 - r² + 2iζr), r = f/f_mode: ×1.12 at 6.5 Hz, ×1.33 at 10 Hz for 20 Hz",
    )
    flex_zeta: float = Field(0.05, ge=0, le=1, description="flexible mode damping; estimate")
    flex_inertia_fraction: float = Field(
        0.06,
        gt=0,
        lt=0.9,
        description="fraction of the link inertia (not the load's) in the distal mode; estimate",
    )

    @model_validator(mode="after")
    def _prony_lengths(self) -> Joint:
        if len(self.prony_fractions) != len(self.prony_taus_s) or len(self.prony_taus_s) > 2:
            raise ValueError(
                "joint.prony_fractions and joint.prony_taus_s must have the same length (0 to 2)"
            )
        if any(t <= 0 for t in self.prony_taus_s) or any(f < 0 for f in self.prony_fractions):
            raise ValueError("joint.prony_taus_s must be > 0 and joint.prony_fractions >= 0")
        return self


class Actuation(_Frozen):
    """Three bellows (paper Fig. 2, eqs. 6-7; their angles: ``mechanics.bellows_angles_deg``)."""

    eta_nm_per_bar: float = Field(
        10.0, gt=0, le=100, description="η_g, effective area × moment arm [N·m/bar]; estimate"
    )
    eta_shrink_at_limit: float = Field(
        0.15, ge=0, lt=1, description="fractional loss of η_g at the joint limit; estimate"
    )
    bellows_volume_l: float = Field(0.3, gt=0.01, le=10, description="V0 per bellows [L]; estimate")
    bellows_axial_area_m2: float = Field(
        1.5e-3, ge=0, le=0.05, description="bellows area for the axial volume change; estimate"
    )
    burst_pressure_bar: float = Field(6.0, gt=0, le=50, description="actuator burst; paper Sec. II")


class Pneumatics(_Frozen):
    """Valves (ISO 6358 flow), chambers (Richer & Hurmuzlu 2000), sensors."""

    supply_pressure_bar: float = Field(5.0, gt=0, le=20, description="supply, gauge; estimate")
    atmosphere_bar_abs: float = Field(1.01325, gt=0.5, le=1.2, description="ambient [bar abs]")
    temperature_k: float = Field(293.15, gt=200, le=400, description="air temperature [K]")
    sonic_conductance_dm3_s_bar: float = Field(
        1.0, gt=0, le=50, description="valve C, supply and exhaust [dm³/(s·bar)]; estimate"
    )
    critical_ratio: float = Field(0.35, gt=0, lt=1, description="valve b; estimate (ISO 6358)")
    laminar_ratio: float = Field(
        0.995, gt=0.9, lt=1, description="pressure ratio above which flow is linear; estimate"
    )
    polytropic_in: float = Field(1.4, ge=1, le=1.4, description="charging exponent")
    polytropic_out: float = Field(1.0, ge=1, le=1.4, description="exhausting exponent")
    polytropic_volume: float = Field(1.2, ge=1, le=1.4, description="volume-change exponent")
    spool_freq_hz: float = Field(100.0, gt=1, le=1000, description="spool bandwidth; estimate")
    spool_zeta: float = Field(0.7, gt=0, le=5, description="spool damping ratio; estimate")
    spool_deadband: float = Field(0.01, ge=0, lt=0.5, description="fraction of stroke; estimate")
    sensor_noise_bar: float = Field(0.002, ge=0, le=0.1, description="σ pressure sensor; estimate")
    sensor_range_bar: float = Field(10.0, gt=0, le=50, description="sensor full scale")
    sensor_bits: int = Field(12, ge=4, le=24, description="sensor quantisation; estimate")
    line_delay_s: float = Field(
        0.0,
        ge=0,
        le=1,
        description="transport delay of the pressure setpoints to the valve board [s] (long "
        "pneumatic lines, valve dead time, fieldbus); whole inner ticks (rounded)",
    )


class MotionCapture(_Frozen):
    """Marker-based motion capture (the paper uses Vicon)."""

    rate_hz: int = Field(200, ge=10, le=1000, description="frame rate; estimate")
    latency_ms: float = Field(5.0, ge=0, le=100, description="capture-to-available; estimate")
    marker_noise_mm: float = Field(
        0.1, ge=0, le=10, description="σ per coordinate of the tip marker; paper: sub-mm"
    )
    dropout_probability: float = Field(1e-3, ge=0, le=0.5, description="per frame; estimate")


class Gripper(_Frozen):
    """Suction cup on a vacuum ejector."""

    cup_diameter_m: float = Field(0.030, gt=0.005, le=0.2, description="cup Ø; estimate")
    vacuum_bar: float = Field(-0.6, ge=-1.0, lt=0, description="sealed vacuum, gauge; estimate")
    vacuum_tau_s: float = Field(0.03, gt=0, le=1, description="vacuum build-up τ; estimate")
    unsealed_vacuum_bar: float = Field(-0.05, ge=-1, le=0, description="open-cup vacuum; estimate")
    eject_bar: float = Field(0.3, gt=0, le=3, description="ejection pulse pressure; estimate")
    eject_tau_s: float = Field(0.003, gt=0, le=0.1, description="ejection purge τ; estimate")
    passive_release_tau_s: float = Field(
        0.3, gt=0, le=10, description="vacuum decay without ejection; estimate"
    )
    release_threshold_bar: float = Field(
        -0.05, ge=-0.5, le=0, description="vacuum above which the object detaches; estimate"
    )
    eject_impulse_ns: float = Field(0.02, ge=0, le=1, description="ejection impulse; estimate")
    seal_lateral_tol_m: float = Field(
        0.008,
        gt=0,
        le=0.1,
        description="lateral offset at which the lip still seals on a 40 mm face; estimate "
        "(30 mm cup: (40 - 30)/2 mm + 3 mm lip compliance)",
    )
    seal_tilt_tol_deg: float = Field(5.0, gt=0, le=45, description="lip compliance; estimate")
    seal_min_force_n: float = Field(1.0, ge=0, le=50, description="contact force to seal; estimate")


class ObjectType(_Frozen):
    """One kind of object the cell may present (``twin.scene.object_types``)."""

    name: str = Field(min_length=1, max_length=64, description="label in the logs")
    mass_kg: float = Field(gt=0, le=5, description="its mass [kg]")


class Scene(_Frozen):
    """Object, tray and box.

    The object's mass is the truth of the simulated cell, known to the twin only (the stack
    at most knows ``pick_and_place.object_mass_kg`` or a prior range). Per trial it is
    ``object_mass_kg``, or drawn from ``object_mass_range_kg`` (uniform) or ``object_types``
    (each equally likely) with the trial's seeded disturbance draw
    (:func:`softarm.twin.disturbances.draw`); the per-trial ``disturbances.load_mass_rel``
    spread multiplies the result.
    """

    object_mass_kg: float = Field(0.2, ge=0, le=5, description="paper: similar to the link")
    object_mass_range_kg: tuple[float, float] | None = Field(
        None, description="[lo, hi] kg: a mass drawn uniformly per trial (overrides the fixed one)"
    )
    object_types: tuple[ObjectType, ...] = Field(
        (), max_length=64, description="objects drawn per trial, equally likely (overrides both)"
    )
    pick_alpha_deg: float = Field(-30.0, ge=-70, le=70, description="object location α")
    pick_beta_deg: float = Field(0.0, ge=-70, le=70, description="object location β")
    object_face_radius_m: float = Field(
        0.351, gt=0.05, le=2.0, description="radius of the object's face from the pivot [m]"
    )
    contact_stiffness_n_m: float = Field(5000.0, gt=0, le=1e6, description="object on tray")
    tray_slot_halfwidth_deg: float = Field(4.0, gt=0, le=45, description="pocket half-width in α")
    tray_halfwidth_deg: float = Field(12.0, gt=0, le=90, description="tray half-width in α")
    tray_rim_deg: float = Field(5.0, ge=0, le=45, description="rim height above pick β")
    place_alpha_deg: float = Field(30.0, ge=-70, le=70, description="box centre α")
    place_beta_deg: float = Field(0.0, ge=-70, le=70, description="box centre β")
    box_drop_m: float = Field(0.08, gt=0, le=2, description="box top below the place pose")
    box_halfwidth_m: float = Field(0.05, gt=0, le=1, description="half-width of the box opening")

    @model_validator(mode="after")
    def _mass_range(self) -> Scene:
        r = self.object_mass_range_kg
        if r is not None and not 0.0 < r[0] <= r[1] <= 5.0:
            raise ValueError(f"object_mass_range_kg must satisfy 0 < lo <= hi <= 5 kg, got {r}")
        return self


class Disturbances(_Frozen):
    """Per-trial non-repetitive disturbances (1σ unless stated); twin.md table."""

    enabled: bool = True
    load_mass_rel: float = Field(0.05, ge=0, le=0.5)
    object_position_m: float = Field(0.002, ge=0, le=0.05)
    vacuum_timing_rel: float = Field(0.15, ge=0, le=1)
    eject_strength_rel: float = Field(0.25, ge=0, le=1)
    supply_ripple_bar: float = Field(0.07, ge=0, le=1, description="amplitude")
    supply_ripple_hz: float = Field(2.0, ge=0, le=100)
    gain_drift_rel: float = Field(0.02, ge=0, le=0.5)
    torque_noise_nm: float = Field(0.02, ge=0, le=1, description="RMS, band-limited")
    torque_noise_corner_hz: float = Field(50.0, gt=0, le=500)


class Effects(_Frozen):
    """Switches for each effect of the twin (all on by default)."""

    gravity: bool = True
    pneumatics: bool = True
    volume_change: bool = True
    stiffness_from_pressure: bool = True
    cubic_stiffening: bool = True
    eta_shrink: bool = True
    viscoelastic: bool = True
    flex_mode: bool = True
    axial: bool = True
    joint_limits: bool = True
    sensor_noise: bool = True
    mocap_noise: bool = True
    mocap_dropouts: bool = True
    damping: bool = True


class TwinParams(_Frozen):
    """All parameters of the simulated arm."""

    mechanics: Mechanics = Mechanics()
    joint: Joint = Joint()
    actuation: Actuation = Actuation()
    pneumatics: Pneumatics = Pneumatics()
    mocap: MotionCapture = MotionCapture()
    gripper: Gripper = Gripper()
    scene: Scene = Scene()
    disturbances: Disturbances = Disturbances()
    effects: Effects = Effects()
    faults: tuple[FaultSpec, ...] = Field(
        (), description="injected faults (simulation only; softarm.twin.faults)"
    )
    substeps: int = Field(
        1,
        ge=1,
        le=50,
        description="RK4 steps per inner tick; 1 keeps the angle within 0.02° of an 8-step "
        "reference on aggressive setpoint steps (tests/test_twin_integration.py)",
    )
