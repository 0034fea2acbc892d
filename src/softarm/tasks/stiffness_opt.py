r"""Outer optimisation of the planned stiffness path :math:`\bar p(t)` on the identified model.

Everything here is predicted from the identified LPV model, the feedback configuration and the
planned cycle (never from the twin): per axis the LTV closed loop of :mod:`softarm.ilc.ltv` along
the cycle's :math:`(\bar p(t_k), m(t_k))`, with the loop delay of the learning
(:func:`softarm.tasks.learning.loop_delay_samples`).

Figures of a path (:func:`predict`)
-----------------------------------
``lag``
    Iteration 0 (feedback alone): :math:`e^0 = \hat r_{out} - \hat y` with :math:`\hat y` the LTV
    response to the planned reference from the loop's rest at :math:`r_0`; RMS and max [deg]
    over the ``carry`` phase — the velocity lag the learning has to remove.
``eject``
    Disturbance sensitivity at the ejection: the peak angle [deg] of the LTV response to an
    angular impulse of 1 mN·m·s on the joint at the start of ``eject``, over ``eject`` to the
    start of ``return``. The model is linear, so this is the non-repetitive ejection error per
    unit of impulse; the ratio to the constant-p̄ cycle is what matters.
``eject_step``
    The same for a torque step of 10 mN·m from the start of ``eject`` on (the object's weight
    leaving the cup: the gravity torque the feed-forward and the integrator must give back), peak
    angle [deg] over the same window.
``cost``
    :math:`\int (\bar p - \bar p_{base})^2\,dt` [bar²·s] (the extra pressure held, a proxy for
    air and for the bellows' fatigue) and the static bellows headroom
    :math:`\min_k (p_{max} - \max_i p_{i,k})` [bar] for the pose held at each sample
    (Delta Representation ξ of the arm, :func:`softarm.control.feedforward.static_hold_dp`),
    over the phases the path acts on (``carry`` to the end of ``return``): what stiffening
    takes away from the Δp the controller can still command.

Objective (:func:`objective`)
-----------------------------
.. math::

    J(c) = \sum_{i \in \{\alpha, \beta\}} \Big[\frac{E_i(c)}{E_i(0)} + \frac{S_i(c)}{S_i(0)}
        + w_{lag}\,\frac{\mathrm{RMS}(e^0_i(c))}{\mathrm{RMS}(e^0_i(0))}\Big]
        + \lambda \frac{\int (\bar p - \bar p_{base})^2 dt}{(\bar p_{hi} - \bar p_{lo})^2\,T_{cyc}},

(:math:`E` the impulse peak, :math:`S` the step peak), minimised over the three coefficients
:math:`c \in [0, c_{max}]` (the identified range; the bellows limit as a constraint on the
static headroom ≥ ``headroom_min_bar``) with SciPy's SLSQP from :math:`c = c_{max}/2`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from softarm.allocation import xi
from softarm.control import stiffness_path as sp
from softarm.control import trajectories as tr
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.control.feedforward import static_hold_dp
from softarm.ilc import ltv
from softarm.model.params import AXES

Array = NDArray[np.float64]
IMPULSE_NMS = 1e-3  # angular impulse of the sensitivity figure [N·m·s]
STEP_NM = 1e-2  # torque step of the load-release figure [N·m]


def _window(traj: tr.Trajectory, first: str, last_excl: str) -> slice:
    return slice(traj.phase(first).start, traj.phase(last_excl).start)


def headroom_bar(traj: tr.Trajectory, model: LPVModelLike, limits: tr.TrajectoryLimits) -> Array:
    """Static bellows headroom :math:`p_{max} - \\max_i p_i` [bar] per sample."""
    if limits.bellows is None or limits.gravity_dir is None:
        raise ValueError("headroom_bar needs TrajectoryLimits.bellows and gravity_dir")
    dps = [
        static_hold_dp(model, a, b, p, m, gravity_dir=limits.gravity_dir)
        for a, b, p, m in zip(
            traj.alpha_rad, traj.beta_rad, traj.pbar_bar, traj.mass_kg, strict=True
        )
    ]
    dpa, dpb = np.array(dps).reshape(-1, 2).T
    p_all = np.vstack(xi(traj.pbar_bar, dpa, dpb, limits.bellows))
    return np.asarray(limits.p_max_bar - np.max(p_all, axis=0), dtype=float)


def predict(
    model: LPVModelLike,
    fb: FeedbackConfig,
    traj: tr.Trajectory,
    base: tr.Trajectory,
    limits: tr.TrajectoryLimits,
    delay_samples: int = 0,
) -> dict[str, Any]:
    """The figures of the module docstring for ``traj`` (``base``: the same cycle, constant p̄)."""
    n = traj.n_samples
    carry = traj.phase("carry")
    k0 = traj.phase("eject").start
    win = _window(traj, "eject", "return")
    out: dict[str, Any] = {"lag": {}, "eject_peak_deg": {}, "eject_step_peak_deg": {}}
    for a in AXES:
        loops = ltv.ltv_loops(model, fb, a, traj.pbar_bar, traj.mass_kg, delay_samples)
        r = np.asarray(getattr(traj, f"{a}_rad"), dtype=float)
        z0 = ltv.equilibrium(loops[0], float(r[0]))
        y = ltv.ltv_response(loops, r, z0)
        e = np.degrees(np.append(r[1:], r[-1]) - y)[carry]
        out["lag"][a] = {"rms_deg": float(np.sqrt(np.mean(e**2))), "max_deg": float(np.max(abs(e)))}
        g = ltv.torque_columns(model, loops)
        w = np.zeros(n)
        w[k0] = IMPULSE_NMS / fb.dt_s  # the impulse as one sample of torque
        yd = ltv.ltv_response(loops, np.zeros(n), None, w, g)
        out["eject_peak_deg"][a] = float(np.degrees(np.max(np.abs(yd[win]))))
        w = np.where(np.arange(n) >= k0, STEP_NM, 0.0)  # the load leaving: a torque step
        ys = ltv.ltv_response(loops, np.zeros(n), None, w, g)
        out["eject_step_peak_deg"][a] = float(np.degrees(np.max(np.abs(ys[win]))))
    dp = np.asarray(traj.pbar_bar - base.pbar_bar, dtype=float)
    out["pressure_integral_bar2_s"] = float(np.sum(dp**2) * traj.dt_s)
    path_win = slice(carry.start, traj.phase("return").stop)
    out["headroom_min_bar"] = float(np.min(headroom_bar(traj, model, limits)[path_win]))
    out["pbar_max_bar"] = float(np.max(traj.pbar_bar))
    return out


@dataclasses.dataclass(frozen=True)
class OptimisationSettings:
    """Weights of :func:`objective`: ``w_lag`` (dimensionless), ``lam`` (pressure cost,
    dimensionless), ``headroom_min_bar`` [bar] (bellows-limit constraint)."""

    w_lag: float = 1.0
    lam: float = 1.0
    headroom_min_bar: float = 0.2


def objective(fig: Mapping[str, Any], ref: Mapping[str, Any], norm: float, s: Any) -> float:
    """:math:`J` of the module docstring from the figures of a path and of constant p̄."""
    j = 0.0
    for a in AXES:
        j += fig["eject_peak_deg"][a] / ref["eject_peak_deg"][a]
        j += fig["eject_step_peak_deg"][a] / ref["eject_step_peak_deg"][a]
        j += s.w_lag * fig["lag"][a]["rms_deg"] / ref["lag"][a]["rms_deg"]
    return j + s.lam * fig["pressure_integral_bar2_s"] / norm


def optimise(
    model: LPVModelLike,
    fb: FeedbackConfig,
    base: tr.Trajectory,
    limits: tr.TrajectoryLimits,
    settings: OptimisationSettings | None = None,
    delay_samples: int = 0,
) -> dict[str, Any]:
    """Minimise :func:`objective` over the path's coefficients; returns the path and figures."""
    s = settings if settings is not None else OptimisationSettings()
    lo, hi = model.pbar_range_bar
    cmax = sp.max_coefficients(base, (lo, hi))
    ref = predict(model, fb, base, base, limits, delay_samples)
    norm = (hi - lo) ** 2 * base.duration_s
    cache: dict[tuple[float, ...], dict[str, Any]] = {}

    def figs(c: Array) -> dict[str, Any]:
        key = tuple(np.round(np.clip(c, 0.0, cmax), 12))
        if key not in cache:
            t = sp.apply_path(base, sp.StiffnessPath.from_vector(key), (lo, hi))
            cache[key] = predict(model, fb, t, base, limits, delay_samples)
        return cache[key]

    def headroom_left(c: Array) -> float:
        return float(figs(c)["headroom_min_bar"] - s.headroom_min_bar)

    res = optimize.minimize(
        lambda c: objective(figs(c), ref, norm, s),
        0.5 * cmax,
        method="SLSQP",
        bounds=list(zip(np.zeros_like(cmax), cmax, strict=True)),
        constraints=[{"type": "ineq", "fun": headroom_left}],
        options={"ftol": 1e-6, "maxiter": 60},
    )
    c = np.clip(res.x, 0.0, cmax)
    best = figs(c)
    return {
        "coefficients_bar": dict(zip(sp.COEFFS, map(float, c), strict=True)),
        "max_coefficients_bar": dict(zip(sp.COEFFS, map(float, cmax), strict=True)),
        "objective": objective(best, ref, norm, s),
        "objective_constant": objective(ref, ref, norm, s),
        "converged": bool(res.status == 0),  # SLSQP: 0 = optimisation terminated successfully
        "message": str(res.message),
        "evaluations": len(cache),
        "settings": dataclasses.asdict(s),
        "predicted": best,
        "predicted_constant": ref,
    }
