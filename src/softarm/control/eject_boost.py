r"""A phase-scheduled loop gain around the ejection, chosen from the identified model's margins
(issue #16, docs/feedback.md "The ejection boost").

The cycle's feedback runs at the crossover :math:`\omega_c` (``control.crossover_*``) that the
serial learning and the mass schedule tolerate everywhere. The ejection's errors are not
repetitive (the object's mass, the release instant, the carry's residual), so the learning
cannot remove them; a faster loop can, but a faster loop over the *whole* cycle costs the pick
on weaker arms (docs/feedback.md, "The faster designs"). This module raises the gain only where
it matters, the place dwell, the ejection (E) and the release hold:

.. math::

    \kappa_{i,k} = \kappa_i\,\bigl(1 + (r - 1)\,w_k\bigr), \qquad
    r = \omega_E / \omega_c \ge 1,

with :math:`w_k \in [0, 1]` the window of :class:`BoostWindow` (min-jerk ramps of
``ramp`` samples: up over the last samples of the carry, so that the boost is whole from the
first sample of the place dwell, and down over the last samples of the release hold, so that the
return runs at :math:`\omega_c` again).

The boosted crossover
---------------------
:math:`\omega_E` is the largest crossover whose realised sampled loop (Tustin controller, exact
ZOH plant of the identified model, the loop delay in whole samples, rounded up) keeps the stated
phase margin :math:`\varphi_E` and gain margin :math:`g_E` on both axes at every point of the
(p̄, m) grid (:func:`softarm.control.margins.crossover_for_grid_margins`), never below
:math:`\omega_c`. It is computed from the identified model and the arm description only, so an
arm with a longer delay or a weaker actuation gets a lower one by construction.

Stability while the gain changes
--------------------------------
With the pole-zero cancellation the loop gain is :math:`\kappa\eta/(s(Ts+1))` times the lags,
so both margins fall monotonically in κ: every frozen loop on the way, :math:`\kappa \in
[\kappa_i, r\kappa_i]`, keeps at least :math:`\varphi_E` and :math:`g_E` at every grid point.
The gain changes twice per cycle (a finite number of switches, each over ``ramp`` samples);
the integrator is stored as its output in bar, so a change at zero error does not move the
output. The learning's lifted model over the cycle with the window is the time-varying one of
:mod:`softarm.ilc.ltv` with the frozen-gain matrices of each sample (:func:`boost_loops`); the
certificate of the joint learning against it is
:func:`softarm.tasks.eject_boost_cert.boost_certificate`. Nothing here runs at
1 kHz: one factor per 50 Hz sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from softarm.control.closed_loop import DiscreteClosedLoop, realised_closed_loop
from softarm.control.feedback import FeedbackConfig, LPVModelLike, clip_pbar
from softarm.control.margins import crossover_for_grid_margins

Array = NDArray[np.float64]


def boost_crossover(
    model: LPVModelLike,
    fb: FeedbackConfig,
    base_crossover_rad_s: float,
    *,
    phase_margin_deg: float,
    gain_margin_db: float,
    masses_kg: Sequence[float],
    delay_samples: int,
    crossover_max_rad_s: float,
    pbar_nominal_bar: float | None = None,
) -> float:
    """ω_E [rad/s]: the largest crossover keeping ``phase_margin_deg`` [°] and
    ``gain_margin_db`` [dB] over the (p̄, ``masses_kg``) grid with ``delay_samples`` of loop
    delay, in [``base_crossover_rad_s``, ``crossover_max_rad_s``] (module docstring)."""
    if not base_crossover_rad_s > 0.0:
        raise ValueError(f"base_crossover_rad_s must be > 0, got {base_crossover_rad_s!r}")
    if crossover_max_rad_s <= base_crossover_rad_s:
        return base_crossover_rad_s
    w = crossover_for_grid_margins(
        model,
        fb,
        phase_margin_deg=phase_margin_deg,
        gain_margin_db=gain_margin_db,
        masses_kg=masses_kg,
        delay_samples=delay_samples,
        crossover_min_rad_s=base_crossover_rad_s,
        crossover_max_rad_s=crossover_max_rad_s,
        pbar_nominal_bar=pbar_nominal_bar,
    )
    return max(w, base_crossover_rad_s)


def _smooth(tau: float) -> float:
    t = min(max(tau, 0.0), 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t**2)


@dataclass(frozen=True)
class BoostWindow:
    """The gain factor per cycle sample (module docstring).

    Attributes
    ----------
    start : int
        First sample with the whole boost (the place dwell's first) [samples].
    stop : int
        First sample back at the base gain (the release hold's end) [samples], > start.
    ratio : float
        r = ω_E / ω_c, ≥ 1.
    ramp : int
        Samples of each min-jerk ramp, ≥ 1: strictly between 1 and r on [start − ramp, start)
        and on [stop − ramp, stop); r on [start, stop − ramp), 1 elsewhere.
    """

    start: int
    stop: int
    ratio: float
    ramp: int = 3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ratio) and self.ratio >= 1.0):
            raise ValueError(f"ratio must be >= 1, got {self.ratio!r}")
        if self.ramp < 1:
            raise ValueError(f"ramp must be >= 1 sample, got {self.ramp!r}")
        if self.stop - self.start < self.ramp:
            raise ValueError(
                f"the boost window [{self.start}, {self.stop}) is shorter than its ramp "
                f"({self.ramp} samples)"
            )

    def weight(self, k: int) -> float:
        """w_k ∈ [0, 1] of sample ``k``."""
        up = _smooth((k - (self.start - self.ramp) + 1) / (self.ramp + 1))
        down = 1.0 - _smooth((k - (self.stop - self.ramp) + 1) / (self.ramp + 1))
        return min(up, down)

    def factor(self, k: int) -> float:
        """κ_k / κ = 1 + (r − 1) w_k."""
        return 1.0 + (self.ratio - 1.0) * self.weight(k)

    def factors(self, n: int) -> Array:
        """The factor of samples 0 … n − 1."""
        return np.array([self.factor(k) for k in range(n)])


class BoostedConfigs:
    """Per-sample controller configurations of a :class:`BoostWindow` over a base ``fb``
    (cached per distinct factor: the window has a few)."""

    def __init__(self, fb: FeedbackConfig, window: BoostWindow) -> None:
        self.base = fb
        self.window = window
        self._cache: dict[float, FeedbackConfig] = {1.0: fb}

    def at(self, k: int) -> FeedbackConfig:
        """The configuration of sample ``k``: κ of both axes times the window's factor."""
        f = self.window.factor(k)
        cfg = self._cache.get(f)
        if cfg is None:
            b = self.base
            cfg = replace(b, kappa_alpha=b.kappa_alpha * f, kappa_beta=b.kappa_beta * f)
            self._cache[f] = cfg
        return cfg


def boost_loops(
    model: LPVModelLike,
    fb: FeedbackConfig,
    window: BoostWindow,
    axis: str,
    pbar_bar: Sequence[float] | float,
    mass_kg: Sequence[float] | float,
    n: int,
    delay_samples: int = 0,
    true_model: LPVModelLike | None = None,
    fraction_s: float = 0.0,
) -> list[DiscreteClosedLoop]:
    """Frozen-gain realised loop of every sample 0 … n − 1 with the window's κ_k (for
    :func:`softarm.ilc.ltv.ltv_lifted`); ``true_model`` (default ``model``) is the plant, the
    controller is designed on ``model``; ``delay_samples`` + ``fraction_s`` [s] of measurement
    delay (:func:`softarm.control.closed_loop.plant_with_delay`)."""
    configs = BoostedConfigs(fb, window)
    p = np.broadcast_to(np.asarray(pbar_bar, dtype=float), (n,))
    m = np.broadcast_to(np.asarray(mass_kg, dtype=float), (n,))
    plant = model if true_model is None else true_model
    cache: dict[tuple[float, float, float], DiscreteClosedLoop] = {}
    out = []
    for k in range(n):
        key = (clip_pbar(model, float(p[k])), float(m[k]), window.factor(k))
        if key not in cache:
            cache[key] = realised_closed_loop(
                plant,
                configs.at(k),
                axis,  # type: ignore[arg-type]
                key[0],
                key[1],
                delay_samples,
                controller_model=model,
                fraction_s=fraction_s,
            )
        out.append(cache[key])
    return out
