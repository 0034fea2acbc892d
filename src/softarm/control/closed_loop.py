"""Nominal closed loop of one axis, as seen by a serial ILC, and its stability over the LPV grid.

Two models of the loop from the reference :math:`r` (where the serial ILC correction enters) to the
measured angle:

(a) *Ideal*: with exact pole-zero cancellation and continuous time, the loop gain is
    :math:`L = \\kappa\\eta/(s (T s + 1))` and

    .. math:: T_{cl}(s) = \\frac{\\kappa \\eta}{T s^2 + s + \\kappa \\eta}.

(b) *Realised*: the discrete controller exactly as implemented in
    :mod:`softarm.control.feedback` (roll-off, Tustin, 50 Hz) in feedback with the continuous plant
    :math:`G = \\eta/(T s + 1) \\cdot 1/(J s^2 + d s + k)` discretised exactly with a zero-order
    hold (matrix exponential of the augmented matrix), optionally with a measurement delay of
    ``n`` samples in the feedback path. Sampling order: at step k the angle y_k is measured, the
    controller computes u_k, and u_k is held over [k dt, (k+1) dt).

Plant state ``(θ [rad], ω [rad/s], τ [N·m])``:
:math:`J\\dot\\omega = \\tau - d\\omega - k\\theta`, :math:`T\\dot\\tau = \\eta \\Delta p - \\tau`.
Gravity is not part of the linear loop: the feedforward cancels it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

import control as ct
from softarm.control.feedback import (
    FeedbackConfig,
    LPVModelLike,
    controller_matrices,
    scheduled_gains,
)
from softarm.model.params import AXES, Axis

Array = NDArray[np.float64]
_N_FREQ = 600
MAX_DELAY_SAMPLES = 2000  # state dimension bound of the delay line (40 s at 50 Hz)


def nominal_pbar_bar(model: LPVModelLike) -> float:
    """Nominal p̄ [bar]: the middle of ``model.pbar_range_bar`` (paper Sec. V-B: 1.10 bar for
    the range 1.0–1.2 bar)."""
    lo, hi = model.pbar_range_bar
    return 0.5 * (lo + hi)


def pbar_grid_bar(model: LPVModelLike, n: int = 5) -> list[float]:
    """``n`` values of p̄ [bar] evenly over ``model.pbar_range_bar`` (ends included)."""
    return [float(v) for v in np.linspace(*model.pbar_range_bar, n)]


def plant_matrices(
    model: LPVModelLike, axis: Axis, pbar_bar: float, mass_kg: float
) -> tuple[Array, Array, Array]:
    """Continuous (A, B, C) of G_i(s, p̄, m); state (θ, ω, τ), input Δp [bar], output θ [rad]."""
    p = model.axis_params(axis, pbar_bar)
    J = model.inertia(mass_kg)
    A = np.array([[0.0, 1.0, 0.0], [-p.k / J, -p.d / J, 1.0 / J], [0.0, 0.0, -1.0 / p.T]])
    B = np.array([[0.0], [0.0], [p.eta / p.T]])
    C = np.array([[1.0, 0.0, 0.0]])
    return A, B, C


def zoh(A: Array, B: Array, dt: float) -> tuple[Array, Array]:
    """Exact ZOH discretisation: expm([[A, B], [0, 0]] dt) = [[Φ, Γ], [0, I]]."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class DiscreteClosedLoop:
    """Discrete closed loop of one axis: z_{k+1} = A z_k + B r_k, y_k = C z_k + D r_k.

    ``r`` [rad] is the reference (set point + ILC correction), ``y`` [rad] the measured angle.
    State: plant (θ, ω, τ), delay line (n values), controller (e_prev, x_filt, integ).
    """

    A: Array
    B: Array
    C: Array
    D: Array
    dt_s: float
    axis: Axis
    pbar_bar: float
    mass_kg: float
    delay_samples: int

    def to_statespace(self) -> ct.StateSpace:
        """As a python-control discrete ``StateSpace`` with sample time ``dt_s``."""
        return ct.ss(self.A, self.B, self.C, self.D, self.dt_s)

    def markov(self, n: int) -> Array:
        """Impulse-response samples h_0 = D, h_i = C A^{i-1} B (i ≥ 1), length ``n``."""
        h = np.empty(n)
        x = self.B[:, 0].copy()
        for i in range(n):
            if i == 0:
                h[0] = self.D[0, 0]
                continue
            h[i] = float(self.C[0] @ x)
            x = self.A @ x
        return h

    def max_pole_abs(self) -> float:
        """Spectral radius of A (the loop is stable iff < 1)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.A))))


def plant_with_delay(
    model: LPVModelLike,
    axis: Axis,
    pbar_bar: float,
    mass_kg: float,
    dt: float,
    delay: int,
    fraction_s: float = 0.0,
) -> tuple[Array, Array, Array]:
    """ZOH plant followed by a measurement delay of ``delay`` samples + ``fraction_s`` [s].

    Returns (A, B, C), D = 0. A fraction f ∈ (0, dt) is discretised exactly (modified
    z-transform): the angle measured at t_k is θ(t_k − f), kept in the state
    :math:`q_{k+1} = C_p \\Phi(dt - f) x_k + C_p \\Gamma(dt - f) u_k` (``zoh`` over dt − f; the
    input over [t_k, t_{k+1} − f] is u_k), then ``delay`` unit delays. f → 0 gives the
    delay-free sample, f → dt one whole sample more.
    """
    if not 0.0 <= fraction_s < dt:
        raise ValueError(f"fraction_s must be in [0, {dt:g}) s, got {fraction_s!r}")
    Ac, Bc, Cc = plant_matrices(model, axis, pbar_bar, mass_kg)
    Phi, Gam = zoh(Ac, Bc, dt)
    n = Phi.shape[0]
    extra = int(fraction_s > 0.0)
    if delay + extra == 0:
        return Phi, Gam, Cc
    N = n + delay + extra
    A = np.zeros((N, N))
    B = np.zeros((N, 1))
    A[:n, :n] = Phi
    B[:n] = Gam
    if extra:
        Phi_f, Gam_f = zoh(Ac, Bc, dt - fraction_s)
        A[n, :n] = Cc[0] @ Phi_f
        B[n] = Cc[0] @ Gam_f
    else:
        A[n, :n] = Cc[0]
    for i in range(1, delay + extra):
        A[n + i, n + i - 1] = 1.0
    C = np.zeros((1, N))
    C[0, N - 1] = 1.0
    return A, B, C


def _check_delay(delay_samples: int) -> None:
    ok = isinstance(delay_samples, int) and not isinstance(delay_samples, bool)
    if not ok or not 0 <= delay_samples <= MAX_DELAY_SAMPLES:
        raise ValueError(
            f"delay_samples must be an integer in [0, {MAX_DELAY_SAMPLES}], got {delay_samples!r}"
        )


def realised_closed_loop(
    model: LPVModelLike,
    config: FeedbackConfig,
    axis: Axis,
    pbar_bar: float | None = None,
    mass_kg: float = 0.0,
    delay_samples: int = 0,
    controller_mass_kg: float | None = None,
    controller_model: LPVModelLike | None = None,
    fraction_s: float = 0.0,
) -> DiscreteClosedLoop:
    """The implemented discrete controller in feedback with the exactly discretised plant.

    With plant (Φ, Γ, C_p) and controller (A_c, B_c, C_c, D_c) from
    :func:`softarm.control.feedback.controller_matrices`, e = r − C_p x_p:

    .. math::

        x_p^+ &= (\\Phi - \\Gamma D_c C_p) x_p + \\Gamma C_c c + \\Gamma D_c r \\\\
        c^+ &= -B_c C_p x_p + A_c c + B_c r, \\qquad y = C_p x_p.

    ``mass_kg`` is the load on the plant; ``controller_mass_kg`` (default: the same) the load the
    controller is scheduled on, to study a wrong mass schedule; ``controller_model`` (default:
    ``model``) the model the controller is designed and scheduled on, so that ``model`` can be
    a perturbed "true" plant (the learning certificate's uncertainty set). ``fraction_s``
    [s] adds a fractional measurement delay in [0, dt) (:func:`plant_with_delay`).
    """
    _check_delay(delay_samples)
    pbar_bar = nominal_pbar_bar(model) if pbar_bar is None else pbar_bar
    dt = config.dt_s
    m_ctrl = mass_kg if controller_mass_kg is None else controller_mass_kg
    Ap, Bp, Cp = plant_with_delay(model, axis, pbar_bar, mass_kg, dt, delay_samples, fraction_s)
    Ak, Bk, Ck, Dk = controller_matrices(
        scheduled_gains(
            model if controller_model is None else controller_model, config, axis, pbar_bar, m_ctrl
        ),
        config,
    )
    A = np.block([[Ap - Bp @ Dk @ Cp, Bp @ Ck], [-Bk @ Cp, Ak]])
    B = np.vstack([Bp @ Dk, Bk])
    C = np.hstack([Cp, np.zeros((1, Ak.shape[0]))])
    D = np.zeros((1, 1))
    return DiscreteClosedLoop(A, B, C, D, dt, axis, pbar_bar, mass_kg, delay_samples)


def nominal_closed_loop(
    model: LPVModelLike,
    config: FeedbackConfig,
    pbar_bar: float | None = None,
    mass_kg: float = 0.0,
    delay_samples: int = 0,
) -> dict[Axis, DiscreteClosedLoop]:
    """Realised closed loop of both axes at p̄ (default: :func:`nominal_pbar_bar`)."""
    return {
        axis: realised_closed_loop(model, config, axis, pbar_bar, mass_kg, delay_samples)
        for axis in AXES
    }


def ideal_closed_loop(
    model: LPVModelLike, config: FeedbackConfig, axis: Axis, pbar_bar: float | None = None
) -> ct.TransferFunction:
    """Continuous κη/(T s² + s + κη) of ``axis`` at ``pbar_bar`` (independent of the load;
    default :func:`nominal_pbar_bar`)."""
    p = model.axis_params(axis, nominal_pbar_bar(model) if pbar_bar is None else pbar_bar)
    ke = config.kappa(axis) * p.eta
    return ct.tf([ke], [p.T, 1.0, ke])


def ideal_closed_loop_discrete(
    model: LPVModelLike, config: FeedbackConfig, axis: Axis, pbar_bar: float | None = None
) -> ct.StateSpace:
    """Ideal closed loop ZOH-discretised at ``config.dt_s`` (the paper's 2-state A_i, B_i, C_i)."""
    sys = ct.ss(ideal_closed_loop(model, config, axis, pbar_bar))
    return ct.sample_system(sys, config.dt_s, method="zoh")


def loop_gain(
    model: LPVModelLike,
    config: FeedbackConfig,
    axis: Axis,
    pbar_bar: float,
    mass_kg: float,
    delay_samples: int = 0,
) -> ct.StateSpace:
    """Discrete loop gain L(z) = C_d(z) G_zoh(z) z^{-n} (broken at the error)."""
    _check_delay(delay_samples)
    Ap, Bp, Cp = plant_with_delay(model, axis, pbar_bar, mass_kg, config.dt_s, delay_samples)
    Ak, Bk, Ck, Dk = controller_matrices(
        scheduled_gains(model, config, axis, pbar_bar, mass_kg), config
    )
    plant = ct.ss(Ap, Bp, Cp, np.zeros((1, 1)), config.dt_s)
    ctrl = ct.ss(Ak, Bk, Ck, Dk, config.dt_s)
    return ct.series(ctrl, plant)


@dataclass(frozen=True)
class StabilityRow:
    """Stability figures of one axis at one grid point.

    ``gain_margin`` is a factor (inf if the phase never crosses −180° below Nyquist);
    ``phase_margin_deg`` [°]; ``stability_margin`` = min |1 + L| = 1/max|S|; frequencies in rad/s.
    :attr:`delay_margin_s` = φ_m [rad] / ω_gc [s] is the extra loop delay the row tolerates.
    """

    axis: Axis
    pbar_bar: float
    mass_kg: float
    max_pole_abs: float
    gain_margin: float
    phase_margin_deg: float
    stability_margin: float
    gain_crossover_rad_s: float
    phase_crossover_rad_s: float

    @property
    def stable(self) -> bool:
        """Closed loop asymptotically stable (all poles inside the unit circle)."""
        return self.max_pole_abs < 1.0

    @property
    def delay_margin_s(self) -> float:
        """Delay margin φ_m/ω_gc [s] (inf without a gain crossover, 0 if φ_m ≤ 0)."""
        w, pm = self.gain_crossover_rad_s, self.phase_margin_deg
        if not (np.isfinite(w) and w > 0.0 and np.isfinite(pm)):
            return float("inf")
        return max(float(np.radians(pm)) / w, 0.0)


def stability_grid(
    model: LPVModelLike,
    config: FeedbackConfig,
    pbar_values_bar: Sequence[float] | None = None,
    mass_values_kg: Sequence[float] | None = None,
    delay_samples: int = 0,
) -> list[StabilityRow]:
    """Closed-loop poles and loop margins of both axes over a (p̄, m) grid.

    Defaults: 5 values of p̄ over ``model.pbar_range_bar`` and m ∈ {0, 0.1, 0.2, 0.3} kg.
    Margins from python-control ``stability_margins`` of :func:`loop_gain` evaluated exactly on
    600 log-spaced frequencies from 0.01 rad/s to the Nyquist frequency.
    """
    if pbar_values_bar is None:
        pbar_values_bar = pbar_grid_bar(model)
    if mass_values_kg is None:
        mass_values_kg = [0.0, 0.1, 0.2, 0.3]
    # Margins from a dense frequency response, not from python-control's polynomial method: the
    # near-cancelled resonance pole-zero pairs make the polynomial crossings numerically spurious.
    nyquist = np.pi / config.dt_s
    omega = np.logspace(-2, np.log10(0.999 * nyquist), _N_FREQ)
    rows = []
    for axis in AXES:
        for pbar in pbar_values_bar:
            for mass in mass_values_kg:
                cl = realised_closed_loop(model, config, axis, pbar, mass, delay_samples)
                L = loop_gain(model, config, axis, pbar, mass, delay_samples)
                gm, pm, sm, wpc, wgc, _ = ct.stability_margins(ct.frd(L, omega))
                rows.append(
                    StabilityRow(
                        axis=axis,
                        pbar_bar=float(pbar),
                        mass_kg=float(mass),
                        max_pole_abs=cl.max_pole_abs(),
                        gain_margin=float(gm),
                        phase_margin_deg=float(pm),
                        stability_margin=float(sm),
                        gain_crossover_rad_s=float(wgc),
                        phase_crossover_rad_s=float(wpc),
                    )
                )
    return rows


def stability_table(rows: Sequence[StabilityRow]) -> dict[str, list[float | str | bool]]:
    """Column-wise dict of :func:`stability_grid` rows (e.g. for JSON or a report table)."""
    keys = [
        "axis",
        "pbar_bar",
        "mass_kg",
        "max_pole_abs",
        "gain_margin",
        "phase_margin_deg",
        "stability_margin",
        "gain_crossover_rad_s",
        "phase_crossover_rad_s",
    ]
    table: dict[str, list[float | str | bool]] = {k: [getattr(r, k) for r in rows] for k in keys}
    table["delay_margin_s"] = [r.delay_margin_s for r in rows]
    table["stable"] = [r.stable for r in rows]
    return table
