"""Simulated backend: the twin plus its simulated valve board (three 1 kHz PID loops).

Above this boundary the stack sees only :class:`~softarm.backends.base.Measurement`. The twin's
ground truth is available on the separate :attr:`SimBackend.truth` channel for tests, success
judgement and plots.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields

import numpy as np
from numpy.typing import NDArray

from softarm.backends.base import Command, Measurement, Vacuum
from softarm.control.pressure_pid import STATE_SIZE, make_gains
from softarm.simconfig import SimConfig
from softarm.timing import Clock
from softarm.twin import disturbances as dist
from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin.core import NWORK, advance
from softarm.twin.faults import FaultInjector
from softarm.twin.lanes_run import advance_lanes_schedule
from softarm.twin.packing import BAR, pack


@dataclass(frozen=True)
class Truth:
    """Ground truth of the twin at the last measurement (never fed to the controller)."""

    alpha_rad: float
    beta_rad: float
    dalpha_rad_s: float
    dbeta_rad_s: float
    radius_m: float
    p_bar: NDArray[np.float64]
    vacuum_bar: float
    attached: bool
    sealed: bool
    collision: bool
    tip_alpha_rad: float
    tip_beta_rad: float
    load_kg: float


_MASK64 = (1 << 64) - 1
OUTPUT_DRAWS = 6  # uniforms a measurement's pressure sample draws: 3 Box-Muller normals


def rewind_noise(state: int, draws: int) -> int:
    r"""The arm's xorshift64* noise state ``draws`` uniforms earlier.

    Inverts the update of :func:`softarm.twin.core.rand_u01`
    (:math:`s \mathrel{\wedge}= s \gg 12`, :math:`s \mathrel{\wedge}= s \ll 25`,
    :math:`s \mathrel{\wedge}= s \gg 27`, 64-bit), one xorshift at a time in reverse order.
    """
    s = state & _MASK64
    for _ in range(draws):
        s ^= (s >> 27) ^ (s >> 54)
        s = (s ^ (s << 25) ^ (s << 50)) & _MASK64
        s ^= (s >> 12) ^ (s >> 24) ^ (s >> 36) ^ (s >> 48) ^ (s >> 60)
    return s


def _truth(t: NDArray[np.float64]) -> Truth:
    return Truth(
        alpha_rad=float(t[Ly.T_ALPHA]),
        beta_rad=float(t[Ly.T_BETA]),
        dalpha_rad_s=float(t[Ly.T_DALPHA]),
        dbeta_rad_s=float(t[Ly.T_DBETA]),
        radius_m=float(t[Ly.T_R]),
        p_bar=t[Ly.T_P : Ly.T_P + 3].copy(),
        vacuum_bar=float(t[Ly.T_PVAC]),
        attached=bool(t[Ly.T_ATTACHED]),
        sealed=bool(t[Ly.T_SEALED]),
        collision=bool(t[Ly.T_COLLISION]),
        tip_alpha_rad=float(t[Ly.T_TIP_ALPHA]),
        tip_beta_rad=float(t[Ly.T_TIP_BETA]),
        load_kg=float(t[Ly.T_LOAD]),
    )


#: The fields of :class:`Measurement` the twin fills (:func:`_measurement`); the others keep
#: their dataclass defaults (a field added without a plain default fails here, at import).
_FILLED = (
    "tick", "time_s", "frame", "capture_time_s", "alpha_rad", "beta_rad", "valid", "p_bar",
    "vacuum_bar", "tripped", "saturated_ticks", "valve_command", "radius_m",
)  # fmt: skip
_DEFAULTS = {f.name: f.default for f in fields(Measurement) if f.name not in _FILLED}
if MISSING in _DEFAULTS.values():
    raise TypeError(f"Measurement fields {sorted(_DEFAULTS)} need plain defaults here")
_new, _set = object.__new__, object.__setattr__


def _measurement(m: NDArray[np.float64], clock: Clock) -> Measurement:
    """The :class:`Measurement` of the measurement vector ``m`` (layout :mod:`softarm.twin.layout`).

    The 50 Hz boundary: one conversion to Python floats, and the frozen dataclass built the way
    :mod:`pickle` restores one (``object.__new__``, then its instance dictionary), since its
    ``__init__`` sets the fifteen fields one ``object.__setattr__`` at a time: the
    conversion takes 1.8 µs of CPU instead of 3.1 µs (of a 15 µs step with its 20 ticks of
    twin); the object is the same (``tests/test_sim_measurement.py``).
    """
    v = m.tolist()
    tick = int(v[Ly.M_TICK])
    out = _new(Measurement)
    _set(
        out,
        "__dict__",
        {
            **_DEFAULTS,
            "tick": tick,
            "time_s": clock.tick_time(tick),
            "frame": int(v[Ly.M_FRAME]),
            "capture_time_s": clock.tick_time(int(v[Ly.M_CAPTURE_TICK])),
            "alpha_rad": v[Ly.M_ALPHA],
            "beta_rad": v[Ly.M_BETA],
            "valid": bool(v[Ly.M_VALID]),
            "p_bar": m[Ly.M_P : Ly.M_P + 3].copy(),
            "vacuum_bar": v[Ly.M_PVAC],
            "tripped": bool(v[Ly.M_TRIPPED]),
            "saturated_ticks": int(v[Ly.M_SAT]),
            "valve_command": m[Ly.M_U : Ly.M_U + 3].copy(),
            "radius_m": v[Ly.M_RADIUS],
        },
    )
    return out


def _gains(cfg: SimConfig) -> NDArray[np.float64]:
    pl = cfg.pressure_loop
    return make_gains(
        pl.kp_per_bar,
        pl.ki_per_bar_s,
        pl.kd_s_per_bar,
        pl.derivative_tau_s,
        pl.output_limit,
        1.0 / cfg.timing.inner_rate_hz,
        pl.exhaust_gain,
        cfg.safety.max_pressure_bar if pl.fill_ceiling else np.inf,
        pl.ceiling_lead_s,
    )


class SimBackend:
    """One simulated arm behind the backend boundary.

    Parameters
    ----------
    cfg : SimConfig
        Resolved configuration (twin parameters, timing, safety, pressure loops).
    seed : int
        Run seed; trial ``j`` draws its disturbances and noise from ``SeedSequence([seed, j])``.
    record_ticks : bool
        Keep the 1 kHz signals (setpoints, measured and true pressures, valve commands).
    """

    def __init__(self, cfg: SimConfig, seed: int = 0, record_ticks: bool = False) -> None:
        self.cfg = cfg
        self.clock = Clock(cfg.timing.inner_rate_hz, cfg.timing.outer_rate_hz)
        self.seed = seed
        self.record_ticks = record_ticks
        self._nominal = pack(
            cfg.twin,
            cfg.timing.inner_rate_hz,
            cfg.safety.max_pressure_bar,
            # the board vents at half the margin, so that the spool's closing time (a few ms
            # of full flow) keeps the peak below max + margin (fault matrix: stuck valve)
            cfg.safety.max_pressure_bar + 0.5 * cfg.safety.trip_margin_bar,
        )
        self._gains = _gains(cfg)
        self.x = np.zeros(Ly.NX)
        self.d = np.zeros(Ly.ND)
        self.pid = np.zeros((3, STATE_SIZE))
        self.ring = np.full((Ly.RING, Ly.NR), -1.0)
        # transport delay line of the setpoints: D ticks, D + 1 rows (core.advance)
        line_ticks = round(cfg.twin.pneumatics.line_delay_s * cfg.timing.inner_rate_hz)
        self.line = np.zeros((line_ticks + 1, 3))
        self.rng = np.ones(1, dtype=np.uint64)
        self.p = self._nominal.copy()
        self._meas = np.zeros(Ly.NM)
        self._truth = np.zeros(Ly.NT)
        self._nolog = np.zeros((1, Ly.NL))
        self._work = np.empty(NWORK)
        self.tick = 0
        self.trial = -1
        self.mounted_load_kg = 0.0
        self.object_on_tray = False
        self.disturbance = dist.TrialDisturbance()
        self.tick_log: list[NDArray[np.float64]] = []
        self._started = False
        self.faults = FaultInjector(cfg.twin.faults, cfg.timing.inner_rate_hz)
        self._fault_rng = np.random.default_rng(0)

    # --- scenario (simulation only) ---------------------------------------------------------
    def mount_load(self, mass_kg: float) -> None:
        """Fix a load of ``mass_kg`` rigidly at R from the next reset on (no gripper)."""
        if not 0.0 <= mass_kg <= 5.0:
            raise ValueError(f"mass_kg must be in [0, 5] kg, got {mass_kg}")
        self.mounted_load_kg = float(mass_kg)

    def place_object(self, on_tray: bool = True) -> None:
        """Put the object on the tray at the pick location from the next reset on."""
        self.object_on_tray = on_tray

    # --- backend protocol -------------------------------------------------------------------
    def reset(
        self,
        setpoints_bar: NDArray[np.float64],
        settle_s: float = 2.0,
        *,
        trial: int | None = None,
        keep_state: bool = False,
    ) -> Measurement:
        """Start a trial: draw its disturbances, rest ``settle_s`` at the setpoints, tick 0.

        With ``keep_state`` the arm continues from where the previous trial left it (the
        viscoelastic states carry over, as on the real arm); otherwise it starts at rest at
        α = β = 0 with the chambers at the setpoints.
        """
        sp = np.asarray(setpoints_bar, dtype=float).reshape(3)
        self.trial = self.trial + 1 if trial is None else trial
        self.disturbance = dist.draw(self.cfg.twin, self.seed, self.trial)
        self.p = dist.apply(self._nominal, self.cfg.twin, self.disturbance)
        self.p = self.faults.pack(self.p, self.cfg.twin.mechanics.radius_m)
        self._fault_rng = np.random.default_rng([self.seed, self.trial, 1])
        self.rng[0] = np.uint64(self.disturbance.rng_seed)
        if not (keep_state and self._started):
            self.x[:] = 0.0
            self.x[Ly.X_P : Ly.X_P + 3] = (
                sp * BAR + self.cfg.twin.pneumatics.atmosphere_bar_abs * BAR
            )
            self.ring[:] = -1.0
            self.d[:] = 0.0
        else:
            self.ring[:, Ly.R_TICK] -= self.tick  # keep the ring consistent with the new origin
        self.d[Ly.D_TRIPPED] = 0.0
        self.d[Ly.D_COLLISION] = 0.0
        self.d[Ly.D_RELEASED] = 0.0
        self.d[Ly.D_LOST] = 0.0
        self.d[Ly.D_PMAX] = 0.0
        self.d[Ly.D_SAT] = 0.0
        self.d[Ly.D_SEALED] = 0.0
        self.d[Ly.D_SEALED_ONCE] = 0.0
        self.d[Ly.D_REJECTED] = 0.0
        self.d[Ly.D_ATTACHED] = 1.0 if self.mounted_load_kg > 0 else 0.0
        self.d[Ly.D_MOUNTED] = self.d[Ly.D_ATTACHED]
        self.d[Ly.D_LOAD] = (
            self.mounted_load_kg * self.disturbance.load_mass_factor * self.faults.load_factor()
        )
        self.d[Ly.D_ON_TRAY] = 1.0 if self.object_on_tray else 0.0
        self.x[Ly.X_PVAC] = 0.0
        self.pid[:] = 0.0
        self.line[:] = sp  # the line is full of the rest setpoints when the settling starts
        every = self.clock.inner_rate_hz // self.cfg.twin.mocap.rate_hz
        settle_ticks = round(settle_s * self.clock.inner_rate_hz / every) * every
        self._advance(sp, Vacuum.OFF, settle_ticks, -settle_ticks, None)
        self.d[Ly.D_PMAX] = 0.0
        self.tick = 0
        self.tick_log = []
        self._started = True
        return _measurement(self._meas, self.clock)

    def step(self, command: Command, *, fresh_sample: bool = True) -> Measurement:
        """Run one outer period (``clock.ratio`` inner ticks) with the command held.

        The measurement's pressures are a fresh noisy sample of the chambers at the period's
        end, drawn from the arm's one noise stream (:mod:`softarm.twin.core`,
        ``fill_outputs``), which the sensor, torque and capture noise of every tick also draw
        from. A caller that reads the arm more often than the stack's outer period (the virtual
        valve board reports every capture period, :mod:`softarm.sim.board`) passes
        ``fresh_sample=False`` for the reports inside a period: the stream is wound back over
        that sample's draws (:func:`rewind_noise`), so the next tick's sensor samples draw the
        same numbers (the report is the sample the loops read next) and the arm's realisation
        stays the one of the same arm stepped once per outer period (the in-process run).
        """
        n = self.clock.ratio
        sp = np.asarray(command.p_sp_bar, dtype=float).reshape(3)
        if self.faults.faults:
            sp = self.faults.setpoints(sp, self.tick)
        log = np.zeros((n, Ly.NL)) if self.record_ticks else None
        self._advance(sp, command.vacuum, n, self.tick, log)
        if not fresh_sample and self.p[P.E_SNOISE] > 0.0:
            self.rng[0] = np.uint64(rewind_noise(int(self.rng[0]), OUTPUT_DRAWS))
        self.tick += n
        if log is not None:
            self.tick_log.append(log)
        m = _measurement(self._meas, self.clock)
        if self.faults.faults:
            m = self.faults.measurement(m, self._fault_rng)
        return m

    def _advance(
        self,
        sp: NDArray[np.float64],
        vacuum: Vacuum,
        n_ticks: int,
        tick0: int,
        log: NDArray[np.float64] | None,
    ) -> None:
        """Run the compiled 1 kHz loop for ``n_ticks`` from ``tick0`` (per-tick log if given)."""
        advance(
            self.x,
            self.d,
            self.pid,
            self.ring,
            self.rng,
            self.p,
            self._gains,
            sp,
            self.line,
            float(int(vacuum)),
            n_ticks,
            tick0,
            self._meas,
            self._truth,
            log if log is not None else self._nolog,
            log is not None,
            self._work,
        )

    def close(self) -> None:
        """Nothing to release in simulation."""

    # --- ground truth (separate channel) ------------------------------------------------------
    @property
    def truth(self) -> Truth:
        """Ground truth at the last measurement."""
        return _truth(self._truth)

    @property
    def release_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """Tip position and object velocity [m, m/s] at release, if the object left the cup."""
        if not self.d[Ly.D_RELEASED]:
            return None
        return (
            self.d[Ly.D_REL_POS : Ly.D_REL_POS + 3].copy(),
            self.d[Ly.D_REL_VEL : Ly.D_REL_VEL + 3].copy(),
        )

    @property
    def sealed_once(self) -> bool:
        """Whether the cup sealed on the object during this trial."""
        return bool(self.d[Ly.D_SEALED_ONCE])

    @property
    def rejected_pressure_samples(self) -> int:
        """Non-finite pressure samples the valve board rejected since the reset."""
        return int(self.d[Ly.D_REJECTED])

    @property
    def max_pressure_bar(self) -> float:
        """Largest true bellows pressure since the reset [bar gauge]."""
        return float(self.d[Ly.D_PMAX] / BAR)


class SimBatch:
    """A batch of independent simulated arms stepped together (Monte-Carlo, benchmarks).

    Every arm has its own trial disturbances and noise stream; arm ``i`` of a batch gives the
    same signals as a :class:`SimBackend` reset with ``trial=i`` (same seed).
    """

    def __init__(self, cfg: SimConfig, n_arms: int, seed: int = 0) -> None:
        if n_arms < 1:
            raise ValueError(f"n_arms must be >= 1, got {n_arms}")
        self.cfg = cfg
        self.clock = Clock(cfg.timing.inner_rate_hz, cfg.timing.outer_rate_hz)
        self.n = n_arms
        self._arms = [SimBackend(cfg, seed) for _ in range(n_arms)]
        self._gains = self._arms[0]._gains
        self.tick = 0

    def reset(self, setpoints_bar: NDArray[np.float64], settle_s: float = 2.0) -> None:
        """Reset every arm (arm i as trial i) and gather their states into batch arrays."""
        for i, arm in enumerate(self._arms):
            arm.reset(setpoints_bar, settle_s, trial=i)
        self.x = np.stack([a.x for a in self._arms])
        self.d = np.stack([a.d for a in self._arms])
        self.pid = np.stack([a.pid for a in self._arms])
        self.ring = np.stack([a.ring for a in self._arms])
        self.line = np.stack([a.line for a in self._arms])
        self.rng = np.stack([a.rng for a in self._arms])
        self.p = np.stack([a.p for a in self._arms])
        self.meas = np.zeros((self.n, Ly.NM))
        self.truth = np.zeros((self.n, Ly.NT))
        self.tick = 0

    def step(self, setpoints_bar: NDArray[np.float64], vacuum: NDArray[np.float64]) -> None:
        """One outer period for all arms; setpoints (n, 3) [bar gauge], vacuum (n,)."""
        sp = np.asarray(setpoints_bar, dtype=float).reshape(1, self.n, 3)
        self.run_schedule(sp, np.asarray(vacuum, dtype=float).reshape(1, self.n))

    def run_schedule(
        self, setpoints_bar: NDArray[np.float64], vacuum: NDArray[np.float64] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Run an open-loop schedule, setpoints (steps, arms, 3) [bar gauge], in one call.

        Returns the measurement and truth vectors of every outer step, shapes (steps, arms, NM)
        and (steps, arms, NT) (layout: :mod:`softarm.twin.layout`).
        """
        sp = np.ascontiguousarray(setpoints_bar, dtype=float)
        if sp.ndim != 3 or sp.shape[1:] != (self.n, 3):
            raise ValueError(f"setpoints_bar must have shape (steps, {self.n}, 3), got {sp.shape}")
        vac = np.zeros(sp.shape[:2]) if vacuum is None else np.ascontiguousarray(vacuum, float)
        meas = np.zeros((sp.shape[0], self.n, Ly.NM))
        truth = np.zeros((sp.shape[0], self.n, Ly.NT))
        # the arms across SIMD lanes (softarm.twin.lanes_run): the scalar kernel's signals
        advance_lanes_schedule(
            self.x,
            self.d,
            self.pid,
            self.ring,
            self.rng,
            self.p,
            self._gains,
            sp,
            self.line,
            vac,
            self.clock.ratio,
            self.tick,
            meas,
            truth,
        )
        self.tick += self.clock.ratio * sp.shape[0]
        self.meas, self.truth = meas[-1].copy(), truth[-1].copy()
        return meas, truth
