r"""Certificate of the joint learning over the time-varying (LTV) loop of a stiffness path.

The joint learning of ``softarm pick-and-place`` designs its law on the time-invariant nominal loop
(p̄ mid-range, m = 0, :func:`softarm.tasks.learning.nominal_systems`) and certifies it over LTI
plants of the (p̄, m) grid. With a planned :math:`\bar p(t)` the true loop is LTV. This module
certifies the same law (:func:`softarm.tasks.learning.ilc_problem`'s weights; the joint
learning's seal-weighted :math:`W_e`, :func:`softarm.tasks.pick_and_place_run.joint_error_weight`,
is passed in by the caller) over LTV lifted plants along the cycle (:mod:`softarm.ilc.ltv`):

* the planned path with the loop delays of the LTI certificate (the nominal delay, ±
  :func:`~softarm.tasks.learning.delay_spread_samples`, +1 sample of latency);
* the planned load schedule, and no load or ``learning.mass_max_kg`` over the whole cycle (the
  controller scheduled on the load the plant carries, as in the LTI grid);
* the identified parameters' ±kσ corners (``learning.uncertainty_sigmas``) at the nominal delay,
  the whole path scaled by the corner's factors at mid p̄.

and also the law designed on the LTV model itself (:func:`ltv_law`), whose nominal certificate
is the norm-optimal guarantee :math:`\rho, \sigma_{max} < 1`.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.control import trajectories as tr
from softarm.control.closed_loop import nominal_pbar_bar
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.ilc import ltv
from softarm.ilc.certificate import Certificate
from softarm.ilc.lifted import lifted_matrix
from softarm.ilc.norm_optimal import NormOptimalILC
from softarm.ilc.weights import ILCWeights
from softarm.tasks import learning as lt

Array = NDArray[np.float64]


def ltv_plants(
    model: LPVModelLike, fb: FeedbackConfig, axis: str, traj: tr.Trajectory, settings: Any
) -> dict[str, Array]:
    """LTV lifted true plants of ``axis`` along ``traj`` (see the module docstring)."""
    d0 = lt.loop_delay_samples(model, fb)
    spread = lt.delay_spread_samples(model, fb)
    delays = sorted({max(0, d0 + k) for k in range(-spread, spread + 2)})
    p, m = traj.pbar_bar, traj.mass_kg
    out: dict[str, Array] = {}
    for d in delays:
        for tag, mp in (("planned", m), ("0kg", np.zeros_like(m)), ("max", None)):
            plant_m = np.full_like(m, settings.mass_max_kg) if mp is None else mp
            loops = ltv.ltv_loops(model, fb, axis, p, plant_m, d)
            out[f"ltv delay={d} load={tag}"] = ltv.ltv_lifted(loops)
    k = settings.uncertainty_sigmas
    std = getattr(model, "param_std", None)
    if k <= 0 or std is None:
        return out
    pn = nominal_pbar_bar(model)
    nom, sd = model.axis_params(axis, pn), std(axis, pn)  # type: ignore[arg-type]
    rel = {n: getattr(sd, n) / getattr(nom, n) for n in lt.PARAMS}
    rel = {n: (v if math.isfinite(v) else 0.0) for n, v in rel.items()}
    if not any(rel.values()):
        return out
    for signs in itertools.product((-1.0, 1.0), repeat=len(lt.PARAMS)):
        f = {n: max(1.0 + s * k * rel[n], 0.05) for n, s in zip(lt.PARAMS, signs, strict=True)}
        tag = "".join("+" if s > 0 else "-" for s in signs)
        true = lt._PerturbedModel(model, f)
        loops = ltv.ltv_loops(true, fb, axis, p, m, d0, controller_model=model)
        out[f"ltv uncertainty {k:g}sigma {tag}"] = ltv.ltv_lifted(loops)
    return out


def _weights(n: int, fb: FeedbackConfig, settings: Any, w_e: Any, w_du: Any) -> ILCWeights:
    return lt.make_weights(n, fb.dt_s, settings, w_e=w_e, w_du=w_du)


def lti_law(
    model: LPVModelLike, fb: FeedbackConfig, axis: str, n: int, settings: Any, w_e: Any, w_du: Any
) -> tuple[Array, Array]:
    """(Q, L) of the project's law: norm-optimal on the LTI nominal loop."""
    sys = lt.nominal_systems(model, fb)[axis]
    solver = NormOptimalILC(lifted_matrix(sys, n), _weights(n, fb, settings, w_e, w_du))
    return solver.learning_matrices()


def ltv_law(
    model: LPVModelLike,
    fb: FeedbackConfig,
    axis: str,
    traj: tr.Trajectory,
    settings: Any,
    w_e: Any,
    w_du: Any,
) -> tuple[Array, Array, Array]:
    """(Q, L, P) of the law designed on the LTV nominal loop along ``traj`` (nominal delay)."""
    loops = ltv.ltv_loops(model, fb, axis, traj.pbar_bar, traj.mass_kg, lt.loop_delay_samples(
        model, fb))  # fmt: skip
    P = ltv.ltv_lifted(loops)
    Q, L = NormOptimalILC(P, _weights(traj.n_samples, fb, settings, w_e, w_du)).learning_matrices()
    return Q, L, P


def certificates(
    model: LPVModelLike,
    fb: FeedbackConfig,
    traj: tr.Trajectory,
    settings: Any,
    w_e: Any = None,
    w_du: Any = None,
) -> dict[str, Any]:
    """Worst ρ and σ_max per axis of the LTI law and the LTV law over :func:`ltv_plants`."""
    out: dict[str, Any] = {"lti_law": {}, "ltv_law": {}, "ltv_law_nominal": {}, "n_plants": {}}
    for a in ("alpha", "beta"):
        plants = ltv_plants(model, fb, a, traj, settings)
        Q, L = lti_law(model, fb, a, traj.n_samples, settings, w_e, w_du)
        c: Certificate = ltv.ltv_certificate(Q, L, plants)
        out["lti_law"][a] = {"rho": c.rho_max, "sigma_max": c.sigma_max, "worst": c.worst.label}
        Qv, Lv, Pv = ltv_law(model, fb, a, traj, settings, w_e, w_du)
        cv = ltv.ltv_certificate(Qv, Lv, plants)
        out["ltv_law"][a] = {"rho": cv.rho_max, "sigma_max": cv.sigma_max, "worst": cv.worst.label}
        c0 = ltv.ltv_certificate(Qv, Lv, {"own": Pv})
        out["ltv_law_nominal"][a] = {"rho": c0.rho_max, "sigma_max": c0.sigma_max}
        out["n_plants"][a] = len(plants)
    return out
