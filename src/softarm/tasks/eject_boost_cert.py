r"""The joint learning's certificate against the cycle's loop *with* the ejection boost
(:mod:`softarm.control.eject_boost`, docs/feedback.md "The ejection boost").

The serial learning's nominal lifted model is the time-invariant loop at the cycle's crossover
(:func:`softarm.tasks.learning.nominal_systems`). With the boost, the loop the trials run is
time-varying: per sample k the frozen-gain realised loop with :math:`\kappa_k = f_k \kappa`
(:func:`softarm.control.eject_boost.boost_loops`), lifted by
:func:`softarm.ilc.ltv.ltv_lifted` (:math:`P_{ij} = C\Phi(i, j)B_j`). The law
:math:`u^{j+1} = Qu^j + Le^j` of the nominal model is certified against that LTV plant at every
point of the learning's plant set (5 p̄ × the loads of ``learning.mass_max_kg`` × the delays of
:func:`softarm.tasks.learning.certificate_delays`): :math:`\rho(Q - LP_t) < 1` (converges),
:math:`\sigma_{max}(Q - LP_t) < 1` (monotone in the 2-norm of u). Everything from the
identified model; about 2 × 40 lifted matrices of N ≈ 140 samples.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from softarm.control.closed_loop import realised_closed_loop
from softarm.control.eject_boost import BoostWindow, boost_loops
from softarm.control.eject_boost_imc import deviation_loops
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.ilc.certificate import Certificate
from softarm.ilc.ltv import ltv_certificate, ltv_lifted
from softarm.model.params import AXES


def boost_certificate(
    model: LPVModelLike,
    fb: FeedbackConfig,
    window: BoostWindow | None,
    n: int,
    learning_matrices: dict[str, tuple[np.ndarray, np.ndarray]],
    settings: Any,
    path: str = "loop",
) -> dict[str, Certificate]:
    """Per axis the certificate of the law ``learning_matrices[axis] = (Q, L)`` against the
    boosted LTV loop over the plant set (module docstring); ``window`` None: the loop without
    the boost (the time-invariant plants of the learning's own certificate, lifted the LTV way).
    ``path``: ``loop`` (κ raised, :func:`softarm.control.eject_boost.boost_loops`) or
    ``deviation`` (:func:`softarm.control.eject_boost_imc.deviation_loops` with the learning's
    nominal loop as the prediction)."""
    from softarm.tasks import learning as lt

    p_nom, d_nom = lt.nominal_pbar_bar(model), lt.loop_delay_samples(model, fb)

    win = window if window is not None else BoostWindow(0, n, 1.0, 1)
    lo, hi = model.pbar_range_bar
    mmax = settings.mass_max_kg
    masses = sorted({0.0, mmax / 3, 2 * mmax / 3, mmax})
    delays = lt.certificate_delays(model, fb, settings)
    out: dict[str, Certificate] = {}
    for axis in AXES:
        plants = {}
        for p in np.linspace(lo, hi, 5):
            for m in masses:
                for d, frac in delays:
                    if path == "deviation" and window is not None:
                        pred = realised_closed_loop(model, fb, axis, p_nom, 0.0, d_nom)
                        loops = deviation_loops(model, fb, win, pred, axis, float(p), m, n, d, frac)
                    else:
                        loops = boost_loops(
                            model, fb, win, axis, float(p), m, n, d, fraction_s=frac
                        )
                    lab = f"p={p:.3f}bar m={m:.2f}kg delay={d}+{1e3 * frac:g}ms"
                    plants[lab] = ltv_lifted(loops)
        Q, L = learning_matrices[axis]
        out[axis] = ltv_certificate(Q, L, plants)
    return out


def certificate_figures(certs: dict[str, Certificate]) -> dict[str, Any]:
    """JSON-ready worst ρ, σ_max and worst plant per axis."""
    return {
        "spectral_radius": {a: c.rho_max for a, c in certs.items()},
        "sigma_max": {a: c.sigma_max for a, c in certs.items()},
        "worst_plant": {a: c.worst.label for a, c in certs.items()},
        "converges": all(c.converges for c in certs.values()),
        "monotone": all(c.monotone for c in certs.values()),
    }


def with_boost_certificate(
    cfg: Any, model: Any, fb: Any, traj: Any, axes: Any, cert: dict[str, Any]
) -> dict[str, Any]:
    """The joint learning's certificate summary ``cert`` with, when ``control.eject_boost``
    raises the loop gain in a window, the joint law's certificate against that time-varying
    loop (:func:`boost_certificate`, on the path configured) under ``"eject_boost"``; the
    learning then
    converges only if both do (the pipeline's refusal gate sees the combined ``converges``).
    ``axes``: the joint problem's :class:`softarm.ilc.AxisProblem` per axis."""
    if cfg.control.eject_boost == "none":
        return cert
    from softarm.ilc.norm_optimal import NormOptimalILC
    from softarm.tasks import learning as lt
    from softarm.tasks.eject_boost import boost_summary, boost_window

    window = boost_window(cfg, model, traj)
    if window is None:
        return {**cert, "eject_boost": {"window": None, **boost_summary(cfg, model, fb)}}
    nominal = lt.nominal_systems(model, fb)  # the law (Q, L) of each axis's weights, dense
    qls = {
        a: NormOptimalILC.from_system(nominal[a], ax.solver.weights).learning_matrices()
        for a, ax in axes.items()
    }
    figs = certificate_figures(
        boost_certificate(
            model, fb, window, traj.n_samples, qls, cfg.learning, cfg.control.eject_boost_path
        )
    )
    boost = {**boost_summary(cfg, model, fb), "certificate": figs}
    converges = bool(cert["converges"] and figs["converges"])
    return {**cert, "converges": converges, "eject_boost": boost}
