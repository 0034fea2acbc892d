r"""Time-varying (LTV) lifted closed loop along a planned :math:`(\bar p(t), m(t))`.

When p̄ is part of the planned motion (:mod:`softarm.control.stiffness_path`) the loop the
learning sees is no longer time invariant. Per axis and per outer sample :math:`k` the plant is
the identified model at :math:`(\bar p_k, m_k)`, discretised exactly with a zero-order hold over
:math:`[k T_s, (k+1) T_s)`, and the controller is the gain-scheduled PID with the gains of
:math:`(\bar p_k, m_k)` — the runner's :class:`~softarm.control.feedback.FeedbackController`
recomputes them each step from the planned p̄ (clipped to the identified range) and the load it
assumes. With the realised closed loop :math:`(A_k, B_k, C)` of
:func:`softarm.control.closed_loop.realised_closed_loop` at that point,

.. math::

    z_{k+1} = A_k z_k + B_k r_k, \qquad y_k = C z_k,

and the lifted map from :math:`\hat r = [r_0 .. r_{N-1}]` to :math:`\hat y = [y_1 .. y_N]`
(the one-sample shift of :mod:`softarm.ilc.lifted`) is lower triangular, no longer Toeplitz:

.. math::

    P_{ij} = C\,\Phi(i, j)\,B_j \ (i \ge j), \qquad \Phi(i, j) = A_i A_{i-1} \cdots A_{j+1},
    \quad \Phi(j, j) = I.

The controller's integrator is stored as its contribution to the output in bar, so a gain change
leaves the output where it was (bumpless): the frozen-gain matrices at sample k are exactly the
step the controller takes (:func:`~softarm.control.feedback.controller_matrices`). Gravity and the
static feed-forward are not part of the linear loop.

The norm-optimal update and the certificate take this :math:`P` as they take the Toeplitz one:
:class:`~softarm.ilc.norm_optimal.NormOptimalILC` accepts any lifted matrix, and
:func:`ltv_certificate` evaluates :math:`\rho(Q - L P_t)` and :math:`\sigma_{max}(Q - L P_t)` for
every LTV true plant :math:`P_t` (the same path with other delays, loads and identified-parameter
corners).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from softarm.control.closed_loop import (
    DiscreteClosedLoop,
    plant_matrices,
    realised_closed_loop,
    zoh,
)
from softarm.control.feedback import FeedbackConfig, LPVModelLike, clip_pbar
from softarm.ilc.certificate import Certificate, certify_plant

FloatArray = npt.NDArray[np.float64]


def ltv_loops(
    model: LPVModelLike,
    fb: FeedbackConfig,
    axis: str,
    pbar_bar: npt.ArrayLike,
    mass_kg: npt.ArrayLike,
    delay_samples: int = 0,
    controller_model: LPVModelLike | None = None,
    controller_mass_kg: npt.ArrayLike | None = None,
) -> list[DiscreteClosedLoop]:
    """Realised closed loop at every sample's (p̄_k, m_k) (p̄ clipped to the identified range).

    ``controller_mass_kg`` (default ``mass_kg``) is the load the controller is scheduled on and
    ``controller_model`` (default ``model``) the model it is designed on, so ``model`` may be a
    perturbed true plant. Equal points share one discretisation.
    """
    p = np.asarray(pbar_bar, dtype=float).reshape(-1)
    m = np.broadcast_to(np.asarray(mass_kg, dtype=float), p.shape)
    mc = m if controller_mass_kg is None else np.broadcast_to(controller_mass_kg, p.shape)
    cache: dict[tuple[float, float, float], DiscreteClosedLoop] = {}
    out = []
    for pk, mk, mck in zip(p, m, mc, strict=True):
        key = (clip_pbar(model, float(pk)), float(mk), float(mck))
        if key not in cache:
            cache[key] = realised_closed_loop(
                model,
                fb,
                axis,  # type: ignore[arg-type]
                key[0],
                key[1],
                delay_samples,
                controller_mass_kg=key[2],
                controller_model=controller_model,
            )
        out.append(cache[key])
    return out


def ltv_lifted(loops: Sequence[DiscreteClosedLoop]) -> FloatArray:
    r"""Lifted LTV matrix :math:`P_{ij} = C \Phi(i, j) B_j`, shape (N, N), N = ``len(loops)``.

    Column j propagates :math:`B_j` through :math:`A_{j+1}, A_{j+2}, \dots` (one matrix-vector
    product per entry, O(N² n²)).
    """
    n = len(loops)
    if n == 0:
        raise ValueError("ltv_lifted needs at least one sample")
    C = loops[0].C[0]
    P = np.zeros((n, n))
    for j in range(n):
        v = loops[j].B[:, 0].copy()
        P[j, j] = C @ v
        for i in range(j + 1, n):
            v = loops[i].A @ v
            P[i, j] = C @ v
    P[np.abs(P) < np.finfo(float).tiny] = 0.0
    return P


def equilibrium(loop: DiscreteClosedLoop, r0: float) -> FloatArray:
    """State the loop rests in under the constant reference ``r0``: (I − A) z = B r0."""
    n = loop.A.shape[0]
    return np.asarray(np.linalg.solve(np.eye(n) - loop.A, loop.B[:, 0] * r0), dtype=float)


def ltv_response(
    loops: Sequence[DiscreteClosedLoop],
    r: npt.ArrayLike,
    z0: npt.ArrayLike | None = None,
    disturbance: npt.ArrayLike | None = None,
    gamma_d: Sequence[FloatArray] | None = None,
) -> FloatArray:
    """Outputs :math:`y_1 .. y_N` of the LTV loop from state ``z0`` (default 0) under ``r``.

    With ``disturbance`` w_k and per-sample input columns ``gamma_d`` (:func:`torque_columns`)
    the recursion is :math:`z_{k+1} = A_k z_k + B_k r_k + \\Gamma_{d,k} w_k`.
    """
    rr = np.asarray(r, dtype=float).reshape(-1)
    if rr.size != len(loops):
        raise ValueError(f"r has {rr.size} samples, the loop {len(loops)}")
    z = np.zeros(loops[0].A.shape[0]) if z0 is None else np.asarray(z0, dtype=float).copy()
    w = None if disturbance is None else np.asarray(disturbance, dtype=float).reshape(-1)
    y = np.empty(rr.size)
    for k, cl in enumerate(loops):
        z = cl.A @ z + cl.B[:, 0] * rr[k]
        if w is not None and gamma_d is not None and w[k] != 0.0:
            z = z + gamma_d[k] * w[k]
        y[k] = cl.C[0] @ z
    return y


def torque_columns(model: LPVModelLike, loops: Sequence[DiscreteClosedLoop]) -> list[FloatArray]:
    r"""Input column of a torque disturbance w [N·m] on the joint, per sample.

    The plant's :math:`J\dot\omega = \tau + w - d\omega - k\theta` discretised with the same ZOH
    at :math:`(\bar p_k, m_k)`; the column is zero on the delay line and the controller states.
    """
    out = []
    for cl in loops:
        A, _, _ = plant_matrices(model, cl.axis, cl.pbar_bar, cl.mass_kg)
        _, g = zoh(A, np.array([[0.0], [1.0 / model.inertia(cl.mass_kg)], [0.0]]), cl.dt_s)
        col = np.zeros(cl.A.shape[0])
        col[:3] = g[:, 0]
        out.append(col)
    return out


def ltv_certificate(
    Q: FloatArray,
    L: FloatArray,
    plants: Mapping[str, FloatArray],
    reference: npt.ArrayLike | None = None,
    disturbances: Mapping[str, Any] | None = None,
) -> Certificate:
    r"""Certificate of the law :math:`u^{j+1} = Q u^j + L e^j` over LTV lifted true plants.

    Per plant :math:`\rho(Q - L P_t)` (convergence iff < 1) and :math:`\sigma_{max}(Q - L P_t)`
    (monotone in the 2-norm of u iff < 1), with the predicted fixed point for ``reference``
    and the plant's repetitive disturbance ``disturbances[label]`` (default :math:`P_t r`).
    """
    certs = []
    for label, P in plants.items():
        d = None if disturbances is None else disturbances.get(label)
        certs.append(certify_plant(Q, L, np.asarray(P, dtype=float), label, reference, d))
    if not certs:
        raise ValueError("ltv_certificate needs at least one true plant")
    return Certificate(tuple(certs))
