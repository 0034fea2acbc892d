r"""Crossover chosen from the margins of the realised sampled loop over the (p̄, m) grid.

:func:`softarm.control.tuning.crossover_for_phase_margin` reads the phase margin off the
*ideal* continuous loop :math:`\kappa\eta/(s(Ts+1)(\tau_f s+1))\,e^{-s\tau_d}` and is then capped
by ``control.crossover_max_rad_s``. This module instead evaluates the loop the stack really
runs: the Tustin controller of :mod:`softarm.control.feedback` in series with the exactly
ZOH-sampled plant of the identified model and ``delay_samples`` whole samples of measurement
delay (:func:`softarm.control.closed_loop.loop_gain`), at every point of the grid
p̄ ∈ ``model.pbar_range_bar`` (5 points) × m ∈ ``masses_kg``. A crossover ω_c = κη [rad/s] is
*admissible* when at every grid point and on both axes

* the closed loop is asymptotically stable (spectral radius < 1),
* the phase margin is ≥ φ_min [°] and the gain margin ≥ g_min [dB].

With the pole-zero cancellation the loop gain is κη/(s(Ts+1)) times the lags, so both margins
fall monotonically as κ grows; :func:`crossover_for_grid_margins` bisects on ω_c for the largest
admissible one (40 halvings of [ω_lo, ω_hi]). The delay margin of a row is
:math:`\tau_{dm} = \varphi_m / \omega_{gc}` [s]: the extra loop delay that brings the phase
margin to zero at unchanged gain.

Mass-schedule tolerance
-----------------------
The cancellation makes the closed loop depend on the *scheduled* load :math:`\hat m`: the
cancelled modes stay in the loop, and a wrong :math:`\hat m` moves the controller's zeros off
them. :func:`mass_schedule_tolerance` bisects for the largest under- and over-schedule
:math:`|\hat m - m|` [kg] (up to ``span_kg``) that keeps the sampled loop stable; it shrinks as
ω_c rises and is the price of a higher bandwidth (docs/feedback.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from softarm.control.closed_loop import pbar_grid_bar, plant_with_delay, realised_closed_loop
from softarm.control.feedback import (
    FeedbackConfig,
    LPVModelLike,
    controller_matrices,
    scheduled_gains,
)
from softarm.control.tuning import kappa_from_crossover
from softarm.model.params import AXES, Axis

Array = NDArray[np.float64]


def _response(
    A: Array, B: Array, C: Array, D: float, z: NDArray[np.complex128]
) -> NDArray[np.complex128]:
    """C (zI − A)⁻¹ B + D at every ``z`` (batched solve, SISO)."""
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B, (z.size, n, 1)))
    return np.asarray((C[None] @ x)[:, 0, 0] + D, dtype=np.complex128)


def loop_margins(
    model: LPVModelLike,
    fb: FeedbackConfig,
    axis: Axis,
    pbar_bar: float,
    mass_kg: float,
    delay_samples: int,
    n_freq: int = 600,
) -> tuple[float, float, float]:
    r"""(spectral radius, phase margin [°], gain margin [dB]) of the sampled loop of one grid point.

    The loop gain :math:`L(e^{i\omega dt}) = C_d\,G_{zoh}\,z^{-n}` is evaluated exactly on
    ``n_freq`` log-spaced ω in [0.01, 0.999 π/dt] rad/s with numpy (the same loop as
    :func:`softarm.control.closed_loop.loop_gain`). The phase margin is read at the first
    downward crossing of |L| = 1 (linear interpolation in log ω), the gain margin at the first
    crossing of the unwrapped phase through −180° (+inf if none below Nyquist). Fast enough
    for the bisection of :func:`crossover_for_grid_margins`; the reported table stays
    :func:`softarm.control.closed_loop.stability_grid`.
    """
    dt = fb.dt_s
    Ap, Bp, Cp = plant_with_delay(model, axis, pbar_bar, mass_kg, dt, delay_samples)
    Ak, Bk, Ck, Dk = controller_matrices(scheduled_gains(model, fb, axis, pbar_bar, mass_kg), fb)
    w = np.logspace(-2, np.log10(0.999 * np.pi / dt), n_freq)
    z = np.exp(1j * w * dt)
    L = _response(Ak, Bk, Ck, float(Dk[0, 0]), z) * _response(Ap, Bp, Cp, 0.0, z)
    mag, ph = np.abs(L), np.degrees(np.unwrap(np.angle(L)))
    rho = realised_closed_loop(model, fb, axis, pbar_bar, mass_kg, delay_samples).max_pole_abs()
    pm = math.inf
    down = np.nonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
    if down.size:
        i = int(down[0])
        f = float(np.log(mag[i]) / (np.log(mag[i]) - np.log(mag[i + 1])))
        pm = 180.0 + float(ph[i] + f * (ph[i + 1] - ph[i]))
    gm_db = math.inf
    cross = np.nonzero((ph[:-1] > -180.0) & (ph[1:] <= -180.0))[0]
    if cross.size:
        i = int(cross[0])
        f = float((ph[i] + 180.0) / (ph[i] - ph[i + 1]))
        gm_db = -20.0 * float(np.log10(mag[i]) + f * (np.log10(mag[i + 1]) - np.log10(mag[i])))
    return rho, pm, gm_db


def grid_margins(
    model: LPVModelLike,
    fb: FeedbackConfig,
    masses_kg: Sequence[float],
    delay_samples: int,
    pbar_values_bar: Sequence[float] | None = None,
) -> tuple[bool, float, float]:
    """(all stable, min phase margin [°], min gain margin [dB]) over the grid and both axes
    (:func:`loop_margins`)."""
    pbars = pbar_grid_bar(model) if pbar_values_bar is None else pbar_values_bar
    rows = [
        loop_margins(model, fb, a, float(p), float(m), delay_samples)
        for a in AXES
        for p in pbars
        for m in masses_kg
    ]
    return (
        all(r[0] < 1.0 for r in rows),
        min(r[1] for r in rows),
        min(r[2] for r in rows),
    )


def crossover_for_grid_margins(
    model: LPVModelLike,
    fb: FeedbackConfig,
    *,
    phase_margin_deg: float,
    gain_margin_db: float,
    masses_kg: Sequence[float],
    delay_samples: int,
    crossover_min_rad_s: float = 0.5,
    crossover_max_rad_s: float = 60.0,
    pbar_nominal_bar: float | None = None,
) -> float:
    """Largest ω_c [rad/s] in [ω_min, ω_max] whose sampled loop keeps the margins (module doc).

    Parameters
    ----------
    model : LPVModelLike
        Identified model (η for κ = ω_c/η at p̄_nom, and the plant of every grid point).
    fb : FeedbackConfig
        Controller settings (τ_f, period, limit); its κ are replaced.
    phase_margin_deg : float
        φ_min [°], in (0, 90).
    gain_margin_db : float
        g_min [dB], in [0, 40].
    masses_kg : sequence of float
        Loads of the grid [kg].
    delay_samples : int
        Whole samples of loop delay in the margins (the latency rounded up).
    crossover_min_rad_s, crossover_max_rad_s : float
        Search interval [rad/s]; ω_min is returned if even it misses a margin.

    Returns
    -------
    float
        ω_c [rad/s].
    """
    if not 0.0 < phase_margin_deg < 90.0:
        raise ValueError(f"phase_margin_deg must be in (0, 90), got {phase_margin_deg!r}")
    if not 0.0 <= gain_margin_db <= 40.0:
        raise ValueError(f"gain_margin_db must be in [0, 40], got {gain_margin_db!r}")
    if not 0.0 < crossover_min_rad_s < crossover_max_rad_s:
        raise ValueError(
            "crossover_min_rad_s must be in (0, crossover_max_rad_s), got "
            f"{crossover_min_rad_s!r} and {crossover_max_rad_s!r}"
        )

    def ok(w: float) -> bool:
        ka, kb = kappa_from_crossover(model, w, pbar_nominal_bar)
        stable, pm, gm = grid_margins(
            model, replace(fb, kappa_alpha=ka, kappa_beta=kb), masses_kg, delay_samples
        )
        return stable and pm >= phase_margin_deg and gm >= gain_margin_db

    lo, hi = crossover_min_rad_s, crossover_max_rad_s
    if ok(hi):
        return hi
    if not ok(lo):
        return lo
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        if hi / lo < 1.0 + 1e-4:
            break
    return lo


def mass_schedule_tolerance(
    model: LPVModelLike,
    fb: FeedbackConfig,
    axis: Axis,
    pbar_bar: float,
    mass_kg: float,
    delay_samples: int,
    span_kg: float = 0.5,
) -> tuple[float, float]:
    """(under, over) [kg]: the largest |m̂ − m| below/above the load ``mass_kg`` on the plant
    for which the loop scheduled on m̂ stays stable (bisection to 1e-4 kg, at most ``span_kg``;
    ``under`` is at most ``mass_kg`` since m̂ ≥ 0)."""

    def stable(m_hat: float) -> bool:
        cl = realised_closed_loop(
            model, fb, axis, pbar_bar, mass_kg, delay_samples, controller_mass_kg=m_hat
        )
        return cl.max_pole_abs() < 1.0

    out = []
    for sign, span in ((-1.0, min(span_kg, mass_kg)), (1.0, span_kg)):
        if span <= 0.0:
            out.append(0.0)
            continue
        if stable(mass_kg + sign * span):
            out.append(span)
            continue
        lo, hi = 0.0, span
        while hi - lo > 1e-4:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if stable(mass_kg + sign * mid) else (lo, mid)
        out.append(lo)
    return out[0], out[1]


def mass_tolerance_table(
    model: LPVModelLike,
    fb: FeedbackConfig,
    masses_kg: Sequence[float],
    delay_samples: int,
    pbar_bar: float | None = None,
) -> dict[str, list[float]]:
    """Worst (over both axes) under/over-schedule tolerance [kg] per load, at p̄ (default the
    middle of the model's range)."""
    lo, hi = model.pbar_range_bar
    p = 0.5 * (lo + hi) if pbar_bar is None else pbar_bar
    under, over = [], []
    for m in masses_kg:
        tol = [mass_schedule_tolerance(model, fb, a, p, float(m), delay_samples) for a in AXES]
        under.append(float(np.min([t[0] for t in tol])))
        over.append(float(np.min([t[1] for t in tol])))
    return {"mass_kg": [float(m) for m in masses_kg], "under_kg": under, "over_kg": over}
