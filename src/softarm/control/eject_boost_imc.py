r"""The ejection boost on the deviation from the nominal loop's prediction (``control.
eject_boost_path: deviation``; docs/feedback.md "The ejection boost").

Raising κ in the window (:mod:`softarm.control.eject_boost`, path ``loop``) also changes how the
loop follows its reference there, and so the map from the serial correction to the angle that
the learning's nominal model assumes (its certificate against the boosted time-varying loop
loses monotonicity: docs/feedback.md). This path keeps that map. With :math:`C` the scheduled
controller at the cycle's κ (linear in κ: :math:`C_f = f C`), the output is

.. math::

    u_k = C\,(r_k - y_k) + (f_k - 1)\,C\,(\hat y_k - y_k), \qquad
    \hat z_{k+1} = A\hat z_k + B r_k,\ \hat y_k = C_n \hat z_k,

with :math:`(A, B, C_n)` the learning's nominal closed loop (realised, p̄ mid-range, m = 0, the
model's transport delay; :func:`softarm.tasks.learning.nominal_systems`) driven by the same
reference :math:`r` (set point, prefilter and correction) from its equilibrium at
:math:`r_0`. The feedback from y is :math:`f_k C`, so the closed loop's poles and margins are
those of the boosted loop (the stability table of :func:`~softarm.control.eject_boost.
boost_crossover`); :math:`\hat y` is an open-loop signal. When the plant is the nominal model,
:math:`y = \hat y` and the map r → y is the nominal :math:`T = PC/(1 + PC)` for any f:

.. math::

    y = \frac{P C\,(1 + (f - 1) T)}{1 + f P C}\,r = T r,

so the extra term acts only on what the model does not predict: the object's weight the
feedforward does not hold, the release, the carry's residual. The extra path's integrator is
stored in bar like the controller's and held while the output is at its limit and its increment
points outwards (the controller's conditional integration); once the window is over (f = 1) it
is moved into the controller's integrator, which leaves the output unchanged. One model step
and one PID step per axis at 50 Hz.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.control.closed_loop import DiscreteClosedLoop, plant_with_delay
from softarm.control.eject_boost import BoostWindow
from softarm.control.feedback import (
    AxisState,
    FeedbackConfig,
    FeedbackController,
    FeedbackInfo,
    FeedbackState,
    LPVModelLike,
    Pair,
    PIDGains,
    clip_pbar,
    controller_matrices,
    filter_coefficients,
    scheduled_gains,
)
from softarm.model.params import AXES, Axis

Array = NDArray[np.float64]


class DeviationBoost:
    """A :class:`~softarm.control.feedback.FeedbackController` with the deviation boost
    (module docstring); same ``step`` interface. ``k`` is the cycle sample of the next step
    (the policy sets it).

    Parameters
    ----------
    inner : FeedbackController
        The cycle's controller (its κ, schedule, limit and anti-windup).
    window : BoostWindow
        The factor f_k.
    nominal : mapping axis → DiscreteClosedLoop
        The nominal closed loop per axis (r → y).
    """

    def __init__(
        self,
        inner: FeedbackController,
        window: BoostWindow,
        nominal: Mapping[str, DiscreteClosedLoop],
    ) -> None:
        self.inner = inner
        self.window = window
        self.nominal = {a: nominal[a] for a in AXES}
        self.k = 0
        self.z: dict[str, Array] | None = None
        self.extra = {a: AxisState() for a in AXES}
        self.last_extra_bar: Pair = (0.0, 0.0)
        self.last_deviation_rad: Pair = (0.0, 0.0)

    @property
    def config(self) -> Any:
        """The inner controller's configuration."""
        return self.inner.config

    @property
    def model(self) -> Any:
        """The inner controller's model."""
        return self.inner.model

    def initial_state(self, *args: Any, **kwargs: Any) -> FeedbackState:
        """As :meth:`FeedbackController.initial_state`."""
        return self.inner.initial_state(*args, **kwargs)

    def gains(self, *args: Any, **kwargs: Any) -> Any:
        """As :meth:`FeedbackController.gains`."""
        return self.inner.gains(*args, **kwargs)

    def _predict(self, ref_rad: Pair) -> Pair:
        if self.z is None:  # the nominal loop at rest at the first reference
            self.z = {}
            for n, a in enumerate(AXES):
                cl = self.nominal[a]
                size = cl.A.shape[0]
                z0 = np.linalg.solve(np.eye(size) - cl.A, cl.B[:, 0] * ref_rad[n])
                self.z[a] = np.asarray(z0, dtype=np.float64)
        y = [float(self.nominal[a].C[0] @ self.z[a]) for a in AXES]
        return y[0], y[1]

    def _fold(self, state: FeedbackState) -> FeedbackState:
        """Outside the window: the extra integrator moves into the controller's (the output
        does not change), so nothing of the boost outlives the window."""
        moved = [
            replace(state.axis(a), integ_bar=state.axis(a).integ_bar + self.extra[a].integ_bar)
            for a in AXES
        ]
        self.extra = {a: AxisState() for a in AXES}
        return FeedbackState(alpha=moved[0], beta=moved[1])

    def step(
        self,
        state: FeedbackState,
        ref_rad: Pair,
        meas_rad: Pair,
        pbar_bar: float,
        mass_kg: float,
        feedforward_bar: Pair = (0.0, 0.0),
    ) -> tuple[FeedbackState, Pair, FeedbackInfo]:
        """One 50 Hz step (:meth:`FeedbackController.step` plus the extra term)."""
        y_hat = self._predict(ref_rad)
        g = self.window.factor(self.k) - 1.0
        if g == 0.0 and any(self.extra[a].integ_bar != 0.0 for a in AXES):
            state = self._fold(state)
        cfg = self.inner.config
        a, b = filter_coefficients(cfg)
        p = clip_pbar(self.inner.model, pbar_bar)
        extra, d_int, new = [], [], []
        for n, axis in enumerate(AXES):
            s = self.extra[axis]
            gains = scheduled_gains(self.inner.model, cfg, axis, p, mass_kg)
            e = y_hat[n] - meas_rad[n]
            x = a * s.x_filt + b * (e + s.e_prev)
            di = g * gains.ki * cfg.dt_s / 2.0 * (x + s.x_filt)
            rest = g * (gains.kp * x + gains.kd * (e - x) / cfg.tau_f_s)
            extra.append(rest + s.integ_bar + di)
            d_int.append(di)
            new.append((e, x))
        ff = (feedforward_bar[0] + extra[0], feedforward_bar[1] + extra[1])
        out_state, dp, info = self.inner.step(state, ref_rad, meas_rad, pbar_bar, mass_kg, ff)
        for n, axis in enumerate(AXES):
            outward = info.dp_unsat_bar[n] - dp[n]
            held = cfg.anti_windup and outward * d_int[n] > 0.0
            integ = self.extra[axis].integ_bar + (0.0 if held else d_int[n])
            self.extra[axis] = AxisState(new[n][0], new[n][1], integ)
        for axis in AXES:
            cl = self.nominal[axis]
            n = AXES.index(axis)
            assert self.z is not None
            self.z[axis] = cl.A @ self.z[axis] + cl.B[:, 0] * ref_rad[n]
        self.last_extra_bar = (extra[0], extra[1])
        self.last_deviation_rad = (y_hat[0] - meas_rad[0], y_hat[1] - meas_rad[1])
        return out_state, dp, info


def deviation_loops(
    model: LPVModelLike,
    fb: FeedbackConfig,
    window: BoostWindow,
    nominal: DiscreteClosedLoop,
    axis: Axis,
    pbar_bar: float,
    mass_kg: float,
    n: int,
    delay_samples: int = 0,
    fraction_s: float = 0.0,
) -> list[DiscreteClosedLoop]:
    r"""The linear loop of :class:`DeviationBoost` at every sample 0 … n − 1 (for
    :func:`softarm.ilc.ltv.ltv_lifted`): the plant at (``pbar_bar``, ``mass_kg``) with
    ``delay_samples`` + ``fraction_s`` of measurement delay, the controller (C_c) and the extra
    path (at κ (f_k − 1), C_k') scheduled there, and the ``nominal`` loop's prediction (A_m, B_m,
    C_m). State :math:`s = (x, c, c', z_m)`, input r:

    .. math::

        u &= C_c c + D_c (r - C_p x) + C'_k c' + D'_k (C_m z_m - C_p x) \\
        x^+ &= A_p x + B_p u, \quad c^+ = A_c c + B_c (r - C_p x), \\
        c'^+ &= A'_k c' + B'_k (C_m z_m - C_p x), \quad z_m^+ = A_m z_m + B_m r.
    """
    Ap, Bp, Cp = plant_with_delay(
        model, axis, pbar_bar, mass_kg, fb.dt_s, delay_samples, fraction_s
    )
    p = clip_pbar(model, pbar_bar)
    gains = scheduled_gains(model, fb, axis, p, mass_kg)
    Ac, Bc, Cc, Dc = controller_matrices(gains, fb)
    Am, Bm, Cm = nominal.A, nominal.B, nominal.C
    npl, nc, nm = Ap.shape[0], Ac.shape[0], Am.shape[0]
    size = npl + 2 * nc + nm
    ix, ic, ie, im = 0, npl, npl + nc, npl + 2 * nc
    cache: dict[float, DiscreteClosedLoop] = {}
    out = []
    for k in range(n):
        g = window.factor(k) - 1.0
        loop = cache.get(g)
        if loop is None:
            scaled = PIDGains(g * gains.kp, g * gains.ki, g * gains.kd)
            Ae, Be, Ce, De = controller_matrices(scaled, fb)
            # u = U s + V r
            U = np.zeros((1, size))
            U[:, ix:ic] = -(Dc + De) @ Cp
            U[:, ic:ie] = Cc
            U[:, ie:im] = Ce
            U[:, im:] = De @ Cm
            V = Dc
            A = np.zeros((size, size))
            B = np.zeros((size, 1))
            A[ix:ic] = Bp @ U
            A[ix:ic, ix:ic] += Ap
            B[ix:ic] = Bp @ V
            A[ic:ie, ix:ic] = -Bc @ Cp
            A[ic:ie, ic:ie] = Ac
            B[ic:ie] = Bc
            A[ie:im, ix:ic] = -Be @ Cp
            A[ie:im, ie:im] = Ae
            A[ie:im, im:] = Be @ Cm
            A[im:, im:] = Am
            B[im:] = Bm
            C = np.zeros((1, size))
            C[:, ix:ic] = Cp
            loop = DiscreteClosedLoop(
                A, B, C, np.zeros((1, 1)), fb.dt_s, axis, p, mass_kg, delay_samples
            )
            cache[g] = loop
        out.append(loop)
    return out
