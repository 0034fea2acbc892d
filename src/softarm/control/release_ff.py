r"""Release-synchronised feedforward: the load's gravity compensation removed in step with the
physical release of the object (phase (E), docs/feedback.md "The release feedforward").

The stack commands the ejection at outer sample :math:`k_E` (time origin :math:`t = 0`); the
object leaves the cup :math:`\delta` [s] later (the release delay: the ejector's purge, estimated
from the stack's own measurements, :mod:`softarm.control.release_timing`). From then on the load's
gravity torque :math:`\tau` [N·m] (:func:`softarm.control.release_bound.release_torque_nm`) is
gone, while the bellows still push with the load's gravity feedforward. The feedforward's
load share is removed by the *release weight* :math:`w_n` at sample :math:`k_E + n`
(the feedforward is :math:`\Delta p_{ff}(m (1 - w_n))`): a staircase held over each period
(zero-order hold), which reaches the torque through the identified transport delay
:math:`\tau_d` and the identified pressure-to-torque lag :math:`T` of the model
(:math:`\dot p = (w(t - \tau_d) - p)/T`). The net torque on the joint is
:math:`\tau\,(H(t - \delta) - p(t))`, acting on the loaded inertia :math:`J_m` before the release
and on the unloaded one :math:`J_0` after it:

.. math:: J(t)\,\ddot\theta + d\,\dot\theta + k\,\theta = \tau\,(H(t - \delta) - p(t)).

:func:`release_weights` chooses :math:`w_n`, n = −``n_before`` … ``n_after``, by least squares:
it minimises :math:`\int_{-n_b dt}^{t_{end}} \theta^2\,dt` (the angle excursion the release
leaves, on a grid of ``substeps`` points per period, up to ``horizon`` periods after
:math:`k_E`) with :math:`w_n = 0` before the window and :math:`w_n = 1` after it; :math:`\theta`
is linear in the weights, so this is one small linear least-squares problem, solved once per
cycle (from the identified model at the place pose's p̄; 50 Hz outer loop, nothing at 1 kHz).
With :math:`T \approx \delta` the answer is :math:`w_0 \approx 1`: the whole step at the
ejection command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from softarm.control.feedback import LPVModelLike, clip_pbar
from softarm.model.params import Axis

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ReleaseDesign:
    """The release weights of one cycle.

    Attributes
    ----------
    offsets : tuple of int
        Sample offsets n from the ejection command sample :math:`k_E` (−n_before … n_after).
    weights : tuple of float
        :math:`w_n` [-] for those offsets (0 before, 1 after them).
    delay_s : float
        Release delay δ [s] the design assumed.
    residual_deg : float
        RMS over the design horizon of the predicted angle excursion θ [°] with these weights.
    step_residual_deg : float
        The same for the plain step :math:`w_n = H(n)` (the whole release at :math:`k_E`).
    """

    offsets: tuple[int, ...]
    weights: tuple[float, ...]
    delay_s: float
    residual_deg: float
    step_residual_deg: float

    def weight(self, n: int) -> float:
        """:math:`w_n` at offset n from :math:`k_E` (0 before the window, 1 after it)."""
        if n < self.offsets[0]:
            return 0.0
        if n > self.offsets[-1]:
            return 1.0
        return self.weights[n - self.offsets[0]]


def _flow(J: float, d: float, k: float, T: float, h: float) -> tuple[Array, Array, Array]:
    """Exact step over ``h`` [s] of the state (θ, ω, p) with input w held and the release
    indicator r held: returns (Φ, Γ_w, Γ_r) for x⁺ = Φ x + Γ_w w + Γ_r r."""
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    A[1, :3] = [-k / J, -d / J, -1.0 / J]
    A[1, 4] = 1.0 / J  # the load's torque leaves: + τ r (τ normalised to 1)
    A[2, 2] = -1.0 / T
    A[2, 3] = 1.0 / T
    E = scipy.linalg.expm(A * h)
    return E[:3, :3], E[:3, 3], E[:3, 4]


class _ReleasePlant:
    """The axis of the module docstring on a fine grid (``substeps`` per period) from
    −n_before periods to ``horizon`` periods after the ejection command."""

    def __init__(
        self,
        model: LPVModelLike,
        axis: Axis,
        pbar_bar: float,
        mass_kg: float,
        dt_s: float,
        n_before: int,
        horizon: int,
        substeps: int,
    ) -> None:
        p = model.axis_params(axis, clip_pbar(model, pbar_bar))
        T = max(p.T, 1e-6)
        tau_d = float(getattr(model, "transport_delay_s", 0.0))
        self.h = h = dt_s / substeps
        self.mass = mass_kg
        self.params = (model.inertia(mass_kg), model.inertia(0.0), p.d, p.k, T)
        self.flows = {m: _flow(model.inertia(m), p.d, p.k, T, h) for m in (mass_kg, 0.0)}
        n_fine = (n_before + horizon) * substeps
        self.times = -n_before * dt_s + h * np.arange(n_fine)  # start of each fine step
        self.sample = np.floor((self.times + 0.5 * h - tau_d) / dt_s + 1e-9).astype(int)

    def theta(self, w_of_t: Array, delay_s: float) -> Array:
        """θ [rad per N·m of load torque] at the end of each fine step for the (delayed)
        release weight ``w_of_t`` per fine step and the release at ``delay_s``."""
        x = np.zeros(3)
        out = np.empty(self.times.size)
        jm, j0, d, k, T = self.params
        for i, t in enumerate(self.times):
            if t < delay_s < t + self.h:  # the release inside this step: split it exactly
                Phi, Gw, _ = _flow(jm, d, k, T, delay_s - t)
                x = Phi @ x + Gw * w_of_t[i]
                Phi, Gw, Gr = _flow(j0, d, k, T, t + self.h - delay_s)
                x = Phi @ x + Gw * w_of_t[i] + Gr
            else:
                released = t >= delay_s
                Phi, Gw, Gr = self.flows[0.0 if released else self.mass]
                x = Phi @ x + Gw * w_of_t[i] + Gr * float(released)
            out[i] = x[0]
        return out

    def weights_signal(self, design: ReleaseDesign) -> Array:
        """The staircase of ``design`` on the fine grid."""
        return np.array([design.weight(int(n)) for n in self.sample])


def release_sensitivity(
    model: LPVModelLike,
    axis: Axis,
    pbar_bar: float,
    design: ReleaseDesign,
    mass_kg: float,
    dt_s: float,
    ages_s: tuple[float, float, float],
    torque_nm: float,
) -> tuple[float, float]:
    r"""(Δ²ê [rad], s [rad/s]): the second difference of the measured error
    :math:`\Delta^2 e = e_{k_E+1} - 2 e_{k_E} + e_{k_E-1}` (e = SP − y) the model predicts
    for the release at ``design``'s δ, for frames ``ages_s`` [s] old at the three samples
    (their capture times are :math:`t_k` − age), and its sensitivity
    :math:`s = \partial\Delta^2 e/\partial\delta_{true}` to the true release delay with
    ``design``'s weights held (central difference of ±0.5 ms on the model of the module
    docstring)."""
    plant = _ReleasePlant(model, axis, pbar_bar, mass_kg, dt_s, 2, 3, 100)
    w = plant.weights_signal(design)
    tq = np.array([-dt_s - ages_s[0], -ages_s[1], dt_s - ages_s[2]])
    ends = plant.times + plant.h

    def d2e(delay: float) -> float:
        th = np.interp(tq, ends, plant.theta(w, delay)) * torque_nm
        return float(-(th[2] - 2.0 * th[1] + th[0]))  # e = SP − y: minus the angle

    eps = 5e-4
    slope = (d2e(design.delay_s + eps) - d2e(design.delay_s - eps)) / (2.0 * eps)
    return d2e(design.delay_s), slope


def release_weights(
    model: LPVModelLike,
    axis: Axis,
    pbar_bar: float,
    mass_kg: float,
    dt_s: float,
    delay_s: float,
    torque_nm: float = 1.0,
    *,
    n_before: int = 1,
    n_after: int = 2,
    horizon: int = 5,
    substeps: int = 100,
) -> ReleaseDesign:
    """Least-squares release weights (module docstring) for ``axis`` of the identified model at
    ``pbar_bar`` [bar] with a load of ``mass_kg`` [kg] released ``delay_s`` [s] after the
    ejection command, at the outer period ``dt_s`` [s]. ``torque_nm`` [N·m], the load's torque
    on the axis, only scales the reported residuals (the weights do not depend on it).

    Raises
    ------
    ValueError
        If ``delay_s`` is not in [0, n_after·dt], ``mass_kg`` not ≥ 0, or a count is not
        positive.
    """
    if not (math.isfinite(mass_kg) and mass_kg >= 0.0):
        raise ValueError(f"mass_kg must be in [0, inf), got {mass_kg!r}")
    if n_before < 0 or n_after < 0 or horizon <= n_after or substeps < 1:
        raise ValueError("need n_before >= 0, n_after >= 0, horizon > n_after, substeps >= 1")
    lo, hi = -n_before * dt_s, n_after * dt_s
    if not (math.isfinite(delay_s) and lo - 1e-12 <= delay_s <= hi + 1e-12):
        raise ValueError(f"release delay must be in [{lo:g}, {hi:g}] s, got {delay_s!r}")
    plant = _ReleasePlant(model, axis, pbar_bar, mass_kg, dt_s, n_before, horizon, substeps)
    offsets = tuple(range(-n_before, n_after + 1))
    sample = plant.sample
    tail = (sample > n_after).astype(float)
    n_fine = sample.size

    def simulate(w_of_t: Array) -> Array:
        return plant.theta(w_of_t, delay_s)

    base = simulate(tail)  # the release alone, with the weights' tail w = 1 after the window
    # θ is affine in w: θ(w) = base + Σ_n w_n (θ(e_n) − θ(0)), θ(0) the release alone
    zero = simulate(np.zeros(n_fine))
    A = np.column_stack([simulate((sample == n).astype(float)) - zero for n in offsets])
    w, *_ = np.linalg.lstsq(A, -base, rcond=None)
    theta = base + A @ w
    step = np.array([1.0 if n >= 0 else 0.0 for n in offsets])
    theta_step = base + A @ step
    scale = abs(torque_nm)  # θ above is per N·m of the load's torque
    rms = float(np.degrees(scale * np.sqrt(np.mean(theta**2))))
    rms_step = float(np.degrees(scale * np.sqrt(np.mean(theta_step**2))))
    return ReleaseDesign(offsets, tuple(float(v) for v in w), delay_s, rms, rms_step)
