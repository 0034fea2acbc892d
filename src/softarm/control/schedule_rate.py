r"""How fast the scheduled load may vary: the slowly-varying-parameter bound.

Between grip events the plant's load m is fixed and the controller is scheduled on m̃_n (the
rate-limited estimate). The realised closed loop of an axis (plant, pressure lag, sample and
hold, controller: :func:`softarm.control.closed_loop.realised_closed_loop`) is then
:math:`x_{n+1} = A(\tilde m_n) x_n`. Every frozen A(m̃) on the grid is Schur stable (checked
here), and with :math:`P(\tilde m)` solving :math:`A^\top P A - P = -I`, the function
:math:`V_n = x_n^\top P(\tilde m_n) x_n` decreases along the scheduled loop when

.. math::

    V_{n+1} - V_n = x_n^\top\big(A^\top (P(\tilde m_{n+1}) - P(\tilde m_n)) A - I\big) x_n < 0
    \quad\Leftarrow\quad
    |\tilde m_{n+1} - \tilde m_n| \max\|A\|^2 \max\|\partial P/\partial \tilde m\| < 1 .

So a rate :math:`|d\tilde m/dt| < 1/(dt \max\|A\|^2 \max\|\partial P/\partial\tilde m\|)` keeps
the scheduled loop stable (sufficient, conservative). The maxima run over the model's p̄ grid,
the plant loads m and the scheduled loads m̃ of the prior range (∂P/∂m̃ by central
differences). Only the identified model and the controller are used.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg

from softarm.control.closed_loop import pbar_grid_bar, realised_closed_loop
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.model.params import AXES, Axis


def _lyap(A: np.ndarray) -> np.ndarray:
    """P with AᵀPA − P = −I."""
    return scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(A.shape[0]))


def rate_bound(
    model: LPVModelLike,
    config: FeedbackConfig,
    prior_kg: tuple[float, float],
    n_mass: int = 7,
    pbar_levels: Sequence[float] | None = None,
    dm_kg: float = 1e-3,
    below_kg: float = 0.015,
) -> float:
    """The slowly-varying bound on |dm̃/dt| [kg/s] over the prior range (module docstring),
    for scheduled loads m̃ ≥ m − ``below_kg`` (the schedule starts at the prior's upper end at
    each seal and comes down to the estimate, whose tolerance is 15 g).

    Raises
    ------
    ValueError
        If a frozen closed loop on the grid is not Schur stable (no rate keeps it stable).
    """
    lo, hi = prior_kg
    masses = np.linspace(lo, hi, n_mass)
    levels = pbar_grid_bar(model, 3) if pbar_levels is None else list(pbar_levels)
    a_max = dp_max = 0.0
    for axis in AXES:
        for pbar in levels:
            for m in masses:  # the plant's load
                for mc in masses:  # the scheduled load
                    if mc < m - below_kg - 1e-12:
                        continue

                    def cl(x: float, axis: Axis = axis, pbar: float = pbar, m: float = m) -> Any:
                        return realised_closed_loop(
                            model, config, axis, pbar, float(m), controller_mass_kg=x
                        ).A

                    A = cl(float(mc))
                    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
                    if rho >= 1.0:
                        raise ValueError(
                            f"closed loop of {axis} at p̄ {pbar:.3f} bar, load {m:.3f} kg, "
                            f"scheduled {mc:.3f} kg is not stable (|λ| = {rho:.4f})"
                        )
                    dP = (_lyap(cl(float(mc) + dm_kg)) - _lyap(cl(float(mc) - dm_kg))) / (2 * dm_kg)
                    a_max = max(a_max, float(np.linalg.norm(A, 2)) ** 2)
                    dp_max = max(dp_max, float(np.linalg.norm(dP, 2)))
    return 1.0 / (config.dt_s * a_max * max(dp_max, 1e-300))
