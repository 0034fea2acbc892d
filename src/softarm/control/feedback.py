"""Gain-scheduled angle controller of the paper (Sec. V-A), running at 50 Hz.

Per axis :math:`i \\in \\{\\alpha, \\beta\\}` the paper proposes

.. math::

    C_i(s, \\bar p, m) = \\kappa_i \\frac{J s^2 + d_i s + k_i}{s},
    \\qquad J = (m + M/4) R_0^2,

a PID with proportional gain :math:`\\kappa_i d_i`, integral gain :math:`\\kappa_i k_i` and
derivative gain :math:`\\kappa_i J`. Its zeros cancel the mechanical poles of the plant
:math:`G_i = \\eta_i / (T_i s + 1) \\cdot 1/(J s^2 + d_i s + k_i)`, so the loop gain is
:math:`\\kappa_i \\eta_i / (s (T_i s + 1))` whatever the load ``m``.

Roll-off
--------
:math:`C_i` is improper. The realised controller filters the *whole* PID by one first-order
low-pass,

.. math::

    C_{i,f}(s) = \\kappa_i \\frac{J s^2 + d_i s + k_i}{s (\\tau_f s + 1)},

rather than only the derivative: filtering only the D term moves the zeros (to
:math:`(J + d\\tau_f) s^2 + (d + k\\tau_f) s + k`, a 100 % change of the damping term for the
nominal d = 0.1, k = 10, τ_f = 10 ms) and so spoils the cancellation, while a filter on the whole
controller keeps the zeros exact and only adds the pole :math:`-1/\\tau_f` to the loop gain.
The default :math:`\\tau_f` = 10 ms puts the corner at 100 rad/s (16 Hz): about 10 × above the
closed-loop bandwidth :math:`\\kappa\\eta \\approx 10` rad/s (so the filter costs ≈ 6° of phase at
crossover) and below the 157 rad/s Nyquist frequency of the 50 Hz loop. It bounds the
high-frequency gain to :math:`\\kappa J / \\tau_f` [bar/rad].

Discretisation (dt = 20 ms)
---------------------------
Tustin (trapezoidal) on every state, i.e. :math:`s \\to (2/dt)(z-1)/(z+1)` on :math:`C_{i,f}`.
Tustin matches :math:`C_{i,f}(j\\omega)` to second order in :math:`\\omega\\,dt` (backward Euler
adds a half-sample lag to the integrator and derivative), keeps the controller zeros within
:math:`O((p\\,dt)^3/12)` of the exactly sampled plant poles :math:`e^{p\\,dt}` (backward Euler:
:math:`O((p\\,dt)^2/2)`), and maps stable to stable. With state
:math:`(e_{k-1}, x_{k-1}, I_{k-1})`, at step ``k`` with error :math:`e_k = r_k - y_k`:

.. math::

    x_k &= a\\,x_{k-1} + b\\,(e_k + e_{k-1}), \\quad a = \\frac{2\\tau_f - dt}{2\\tau_f + dt},
    \\; b = \\frac{dt}{2\\tau_f + dt} \\\\
    I_k &= I_{k-1} + \\kappa k \\, \\tfrac{dt}{2} (x_k + x_{k-1}) \\\\
    u_k &= \\kappa d\\, x_k + I_k + \\kappa J\\, (e_k - x_k)/\\tau_f + u_{ff,k}

(:math:`x` is the filtered error; :math:`(e - x)/\\tau_f` is the filtered derivative). The
constraint :math:`\\tau_f \\ge dt/2` keeps the discrete filter pole ``a`` non-negative (no ringing).

Scheduling, bumpless transfer, anti-windup
------------------------------------------
The gains are recomputed every step from ``model.axis_params(axis, p̄)`` and ``model.inertia(m)``.
``I`` is stored as the integral of :math:`\\kappa k x`, i.e. as its contribution to the output in
bar, so a gain change at zero error does not move the output.

The output limit is the set :math:`\\mathcal U(\\bar p)` of Δp for which every bellows setpoint
ξ(p̄, Δp) stays at or below ``p_max_bar − pressure_margin_bar`` (``safety.max_pressure_bar`` and
``control.pressure_margin_bar`` in the stack), intersected with the optional per-axis cap
:math:`|\\Delta p_i| \\le` ``dp_limit_bar``: a convex polygon, the exact hexagon
:math:`\\|S\\Delta p\\|_\\infty \\le p_{max} - \\bar p - \\text{margin}` for the paper's placement
(:mod:`softarm.control.dp_region`), evaluated at the p̄ of the command (not the clipped
scheduling p̄). The unsaturated output :math:`u` is replaced by its nearest point
:math:`P(u)` of :math:`\\mathcal U` (on a face: the component along the face's normal is clipped,
the other kept; with only the cap, the per-axis clip). Anti-windup (conditional integration):
while :math:`u \\notin \\mathcal U`, the integrator of axis i is frozen when its increment points
outwards, :math:`(u - P(u))_i\\, \\Delta I_i > 0`; and it is always kept within
:math:`[\\underline u_i - u_{ff,i}, \\overline u_i - u_{ff,i}]`, the extent of
:math:`\\mathcal U` along axis i. With only the cap this is the per-axis rule
:math:`u_i > \\Delta p_{cap}, \\Delta I_i > 0` (or mirrored) and the box
:math:`[-\\Delta p_{cap} - u_{ff}, \\Delta p_{cap} - u_{ff}]`.

The controller outputs the Delta Representation :math:`(\\Delta p_\\alpha, \\Delta p_\\beta)` [bar];
p̄ is an input chosen by the task and never changed here. A serial ILC correction is added to the
reference by the caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from softarm.allocation import PAPER_GEOMETRY, BellowsGeometry
from softarm.arm_spec import UPRIGHT
from softarm.control.dp_region import DpRegion, dp_region
from softarm.model.params import AXES, Axis, AxisParams

Pair = tuple[float, float]


class LPVModelLike(Protocol):
    """What the controller needs from the identified LPV model (``softarm.model.lpv.LPVModel``)."""

    @property
    def link_mass_kg(self) -> float: ...

    @property
    def radius_m(self) -> float: ...

    @property
    def gravity_m_s2(self) -> float: ...

    @property
    def pbar_range_bar(self) -> tuple[float, float]: ...

    def axis_params(self, axis: Axis, pbar_bar: float) -> AxisParams: ...

    def inertia(self, mass_kg: float) -> float: ...


def _check_range(name: str, value: float, lo: float, hi: float, lo_open: bool = False) -> None:
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise ValueError(f"{name} must be in {left}{lo:g}, {hi:g}], got {value!r}")


@dataclass(frozen=True)
class FeedbackConfig:
    """Configuration of the gain-scheduled controller.

    Attributes
    ----------
    kappa_alpha, kappa_beta : float
        Loop gain κ_i [bar/(N·m·s)], in (0, 1000]. The ideal closed loop is
        κη/(T s² + s + κη); κη ≈ 10 rad/s (κ = 1 for η ≈ 10 N·m/bar) gives a well-damped loop once
        the roll-off and the sample-and-hold lag are included.
    tau_f_s : float
        Roll-off time constant τ_f [s], in [dt/2, 1].
    dp_limit_bar : float or None
        Per-axis cap |Δp_i| ≤ dp_limit_bar [bar], in (0, 10]; None: no cap (the bellows limit
        alone). At least one of ``dp_limit_bar`` and ``p_max_bar`` must be set.
    p_max_bar : float or None
        Highest bellows setpoint the output may produce through ξ [bar], in (0, 50]
        (``safety.max_pressure_bar``); None: no pressure limit (the cap alone).
    pressure_margin_bar : float
        Back-off below ``p_max_bar`` [bar], in [0, p_max_bar).
    dt_s : float
        Controller period [s], in (0, 1]; the paper runs at 50 Hz.
    anti_windup : bool
        Conditional integration while saturated. Switch off only to study windup.
    gravity_dir : (float, float, float)
        Unit gravity direction in the arm's base frame for the gravity feedforward
        (:mod:`softarm.control.feedforward`); default the paper's upright arm (−e_x).
    bellows : BellowsGeometry
        Bellows placement for the Delta Representation ξ that turns the controller's output into
        the three setpoints; default the paper's 120°.
    prefilter : str
        Reference prefilter on the planned set point (:mod:`softarm.control.prefilter`):
        ``"none"`` (the paper's feedback) or ``"inverse"`` (low-order inverse of the nominal
        closed loop, outside the loop; the ILC correction is added after it).
    trial_gain_max_rel : float
        Per-trial gain normalisation from the pre-roll hold (:mod:`softarm.control.trial_gain`),
        the ratio clipped to 1 ± this, in [0, 0.5]; 0: off. The tasks' runners hold the
        reference across their trials.
    measurement_delay_s : float
        Motion-capture latency [s], in [0, 1]: what the prefilter inverts besides the loop,
        and what a fractional-latency certificate covers (``learning.certificate_latency``).
    """

    kappa_alpha: float = 1.0
    kappa_beta: float = 1.0
    tau_f_s: float = 0.01
    dp_limit_bar: float | None = 2.5
    dt_s: float = 0.02
    anti_windup: bool = True
    gravity_dir: tuple[float, float, float] = UPRIGHT
    bellows: BellowsGeometry = PAPER_GEOMETRY
    p_max_bar: float | None = None
    pressure_margin_bar: float = 0.0
    prefilter: str = "none"
    measurement_delay_s: float = 0.0
    trial_gain_max_rel: float = 0.0

    def __post_init__(self) -> None:
        _check_range("trial_gain_max_rel", self.trial_gain_max_rel, 0.0, 0.5)
        if self.prefilter not in ("none", "inverse"):
            raise ValueError(f"prefilter must be 'none' or 'inverse', got {self.prefilter!r}")
        _check_range("measurement_delay_s", self.measurement_delay_s, 0.0, 1.0)
        _check_range("dt_s", self.dt_s, 0.0, 1.0, lo_open=True)
        _check_range("kappa_alpha", self.kappa_alpha, 0.0, 1000.0, lo_open=True)
        _check_range("kappa_beta", self.kappa_beta, 0.0, 1000.0, lo_open=True)
        _check_range("tau_f_s", self.tau_f_s, self.dt_s / 2.0, 1.0)
        if self.dp_limit_bar is not None:
            _check_range("dp_limit_bar", self.dp_limit_bar, 0.0, 10.0, lo_open=True)
        if self.p_max_bar is not None:
            _check_range("p_max_bar", self.p_max_bar, 0.0, 50.0, lo_open=True)
            _check_range("pressure_margin_bar", self.pressure_margin_bar, 0.0, self.p_max_bar)
            if self.pressure_margin_bar >= self.p_max_bar:
                raise ValueError(
                    f"pressure_margin_bar must be below p_max_bar = {self.p_max_bar:g}, "
                    f"got {self.pressure_margin_bar!r}"
                )
        elif self.dp_limit_bar is None:
            raise ValueError("FeedbackConfig needs an output limit: dp_limit_bar or p_max_bar")

    def output_region(self, pbar_bar: float) -> DpRegion:
        """Allowed outputs Δp at stiffness ``pbar_bar`` [bar] (module docstring).

        Raises
        ------
        ValueError
            A p̄ that leaves no room below ``p_max_bar − pressure_margin_bar``.
        """
        return dp_region(
            self.bellows, pbar_bar, self.p_max_bar, self.pressure_margin_bar, self.dp_limit_bar
        )

    def kappa(self, axis: Axis) -> float:
        """κ of ``axis`` [bar/(N·m·s)]."""
        return self.kappa_alpha if axis == "alpha" else self.kappa_beta


@dataclass(frozen=True)
class PIDGains:
    """Scheduled gains of one axis: P = κd [bar/rad], I = κk [bar/(rad·s)], D = κJ [bar·s/rad]."""

    kp: float
    ki: float
    kd: float


def clip_pbar(model: LPVModelLike, pbar_bar: float) -> float:
    """p̄ clipped to the model's identified range (the scheduling variable is never extrapolated)."""
    lo, hi = model.pbar_range_bar
    return min(max(pbar_bar, lo), hi)


def scheduled_gains(
    model: LPVModelLike, config: FeedbackConfig, axis: Axis, pbar_bar: float, mass_kg: float
) -> PIDGains:
    """Gains (κd, κk, κJ) of ``axis`` at stiffness ``pbar_bar`` [bar] and load ``mass_kg`` [kg]."""
    params = model.axis_params(axis, pbar_bar)
    kappa = config.kappa(axis)
    return PIDGains(kp=kappa * params.d, ki=kappa * params.k, kd=kappa * model.inertia(mass_kg))


def filter_coefficients(config: FeedbackConfig) -> tuple[float, float]:
    """Tustin coefficients (a, b) of the roll-off: x_k = a x_{k-1} + b (e_k + e_{k-1})."""
    tau, dt = config.tau_f_s, config.dt_s
    return (2.0 * tau - dt) / (2.0 * tau + dt), dt / (2.0 * tau + dt)


def controller_matrices(
    gains: PIDGains, config: FeedbackConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Discrete state space (A, B, C, D) of one axis, unsaturated, at frozen gains.

    State :math:`c_{k-1} = (e_{k-1}, x_{k-1}, I_{k-1})`, input :math:`e_k` [rad], output
    :math:`u_k` [bar]: :math:`c_k = A c_{k-1} + B e_k`, :math:`u_k = C c_{k-1} + D e_k`.
    These are exactly the equations of :meth:`FeedbackController.step` without the limit.
    """
    a, b = filter_coefficients(config)
    h = gains.ki * config.dt_s / 2.0
    g = gains.kd / config.tau_f_s
    A = np.array([[0.0, 0.0, 0.0], [b, a, 0.0], [h * b, h * (a + 1.0), 1.0]])
    B = np.array([[1.0], [b], [h * b]])
    C = ((gains.kp - g) * A[1] + A[2]).reshape(1, 3)
    D = np.array([[(gains.kp - g) * b + h * b + g]])
    return A, B, C, D


@dataclass(frozen=True)
class AxisState:
    """State of one axis: previous error [rad], filtered error [rad], integrator [bar]."""

    e_prev: float = 0.0
    x_filt: float = 0.0
    integ_bar: float = 0.0


@dataclass(frozen=True)
class FeedbackState:
    """Controller state of both axes."""

    alpha: AxisState = field(default_factory=AxisState)
    beta: AxisState = field(default_factory=AxisState)

    def axis(self, axis: Axis) -> AxisState:
        """State of ``axis``."""
        return self.alpha if axis == "alpha" else self.beta


@dataclass(frozen=True)
class FeedbackInfo:
    """Diagnostics of one step (per axis, order (alpha, beta))."""

    error_rad: Pair
    dp_unsat_bar: Pair
    feedforward_bar: Pair
    integ_bar: Pair
    saturated: tuple[bool, bool]
    gains: tuple[PIDGains, PIDGains]
    pbar_sched_bar: float


class FeedbackController:
    """Gain-scheduled PID C_i(s, p̄, m) with roll-off, Tustin at ``config.dt_s``.

    Parameters
    ----------
    model : LPVModelLike
        Identified LPV model; only its identified parameters are used.
    config : FeedbackConfig
        Gains, roll-off, output limit and period.
    """

    def __init__(self, model: LPVModelLike, config: FeedbackConfig | None = None) -> None:
        self.model = model
        self.config = config if config is not None else FeedbackConfig()

    def initial_state(
        self, error_rad: Pair = (0.0, 0.0), integ_bar: Pair = (0.0, 0.0)
    ) -> FeedbackState:
        """State as if ``error_rad`` had been constant for ever (no derivative kick at start).

        ``integ_bar`` pre-loads the integrators [bar], e.g. with the static pressure of the
        start pose.
        """
        states = [AxisState(e, e, i) for e, i in zip(error_rad, integ_bar, strict=True)]
        return FeedbackState(alpha=states[0], beta=states[1])

    def gains(self, axis: Axis, pbar_bar: float, mass_kg: float) -> PIDGains:
        """Scheduled gains; p̄ is clipped to the model's identified range."""
        return scheduled_gains(
            self.model, self.config, axis, clip_pbar(self.model, pbar_bar), mass_kg
        )

    def step(
        self,
        state: FeedbackState,
        ref_rad: Pair,
        meas_rad: Pair,
        pbar_bar: float,
        mass_kg: float,
        feedforward_bar: Pair = (0.0, 0.0),
    ) -> tuple[FeedbackState, Pair, FeedbackInfo]:
        """One 50 Hz step.

        Parameters
        ----------
        state : FeedbackState
            State from :meth:`initial_state` or the previous step.
        ref_rad : (float, float)
            Reference (α, β) [rad], including any serial ILC correction.
        meas_rad : (float, float)
            Measured (α, β) [rad].
        pbar_bar : float
            Stiffness level p̄ [bar] applied by the task (scheduling variable; clipped to the
            model's identified range).
        mass_kg : float
            Load mass the controller assumes [kg], ≥ 0.
        feedforward_bar : (float, float)
            Feedforward (Δp_α, Δp_β) [bar] added before the limit, e.g. gravity feedforward.

        Returns
        -------
        state : FeedbackState
        dp_bar : (float, float)
            (Δp_α, Δp_β) [bar], inside the output region at ``pbar_bar``
            (:meth:`FeedbackConfig.output_region`).
        info : FeedbackInfo
        """
        values = (*ref_rad, *meas_rad, pbar_bar, mass_kg, *feedforward_bar)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"non-finite controller input: {values!r}")
        if mass_kg < 0.0:
            raise ValueError(f"mass_kg must be in [0, inf), got {mass_kg!r}")
        pbar_sched = clip_pbar(self.model, pbar_bar)
        cfg = self.config
        a, b = filter_coefficients(cfg)
        region = cfg.output_region(pbar_bar)
        lo, hi = region.extent
        new, rests, integs, d_integs, gains_all, errs = [], [], [], [], [], []
        for n, axis in enumerate(AXES):
            s = state.axis(axis)
            g = scheduled_gains(self.model, cfg, axis, pbar_sched, mass_kg)
            e = ref_rad[n] - meas_rad[n]
            x = a * s.x_filt + b * (e + s.e_prev)
            d_integs.append(g.ki * cfg.dt_s / 2.0 * (x + s.x_filt))
            rests.append(g.kp * x + g.kd * (e - x) / cfg.tau_f_s + feedforward_bar[n])
            integs.append(s.integ_bar + d_integs[n])
            new.append((e, x))
            gains_all.append(g)
            errs.append(e)
        if cfg.anti_windup:
            u = np.array(rests) + np.array(integs)
            out = u - region.project(u)  # outward normal while saturated, else 0
            for n, axis in enumerate(AXES):
                if out[n] * d_integs[n] > 0.0:
                    integs[n] = state.axis(axis).integ_bar
                ff = feedforward_bar[n]
                integs[n] = min(max(integs[n], float(lo[n]) - ff), float(hi[n]) - ff)
        unsat = np.array(rests) + np.array(integs)
        sat = region.project(unsat)
        outs = [float(sat[0]), float(sat[1])]
        unsats = [float(unsat[0]), float(unsat[1])]
        sats = [outs[0] != unsats[0], outs[1] != unsats[1]]
        new_states = [AxisState(e, x, i) for (e, x), i in zip(new, integs, strict=True)]
        info = FeedbackInfo(
            error_rad=(errs[0], errs[1]),
            dp_unsat_bar=(unsats[0], unsats[1]),
            feedforward_bar=(feedforward_bar[0], feedforward_bar[1]),
            integ_bar=(integs[0], integs[1]),
            saturated=(sats[0], sats[1]),
            gains=(gains_all[0], gains_all[1]),
            pbar_sched_bar=pbar_sched,
        )
        return FeedbackState(alpha=new_states[0], beta=new_states[1]), (outs[0], outs[1]), info
