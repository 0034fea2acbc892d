r"""A trial's elongation record: how R followed its reference over the pick (measurements only).

From the policy's logged values (:mod:`softarm.control.elongation`): the measured radius
``radius_m`` [m], its reference ``elong_ref_m`` [m] and the loop's ``elong_dpbar_bar`` [bar],
on the 50 Hz grid (log row n is trajectory sample n).

* ``approach_rms_mm``: :math:`\sqrt{\overline{(R_n - R^{ref}_n)^2}}` over the approach samples
  before the measured seal (free space: the reach the plan assumes) [mm], NaN samples skipped;
* ``reach_max_mm``: the largest measured R over the approach and the dwell [mm];
* ``reach_short_mm``: :math:`R^{ref}` at the top of the ramp minus ``reach_max_mm`` (in contact
  the face stops the cup, so a few mm remain even when the reach is right) [mm];
* ``seal_delay_s``: from the start of the approach to the measured seal [s] (None: no seal);
* ``dpbar_max_bar``: the largest δp̄ the loop added [bar] (0 with the feed-forward ramp);
* ``slope_id_mm_per_bar``, ``r_lo_id_mm``: the quasi-static map
  :math:`R = R_{lo} + g\,(\bar p - \bar p_{lo})` identified from this pick's own ramp
  (:func:`fit_elongation`: least squares of the measured R on the measured
  :math:`\bar p = \min_i p_i` over the first ``FREE_SHARE`` of the approach, before the cup
  can touch the object) [mm/bar], [mm].
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from softarm.runner import RunLog
from softarm.tasks.cycle import Cycle

#: share of the approach (from its start) taken as free space for :func:`fit_elongation`
FREE_SHARE = 0.4


def fit_elongation(
    pbar_bar: np.ndarray, radius_m: np.ndarray, pbar_lo_bar: float
) -> tuple[float, float] | None:
    """Least-squares (R_lo [m], g [m/bar]) of R = R_lo + g (p̄ − p̄_lo) on the finite samples;
    None with fewer than 4 of them or a p̄ spread below 10 mbar (no information on g)."""
    ok = np.isfinite(pbar_bar) & np.isfinite(radius_m)
    x, y = pbar_bar[ok] - pbar_lo_bar, radius_m[ok]
    if x.size < 4 or float(np.ptp(x)) < 0.01:
        return None
    g, r_lo = np.polyfit(x, y, 1)
    return float(r_lo), float(g)


def elongation_record(log: RunLog, cycle: Cycle) -> dict[str, Any]:
    """The record of the module docstring; empty when the policy logged no radius."""
    info = log.info
    if "elong_ref_m" not in info:
        return {}
    t = cycle.trajectory
    app, adh = t.phase("approach"), t.phase("adhere")
    stop = max(app.stop, adh.stop)
    r = np.asarray(info["radius_m"], float)[: t.n_samples]
    ref = np.asarray(info["elong_ref_m"], float)[: t.n_samples]
    sealed = np.asarray(info.get("sealed", np.zeros_like(r)), float)[: t.n_samples]
    hit = np.nonzero(sealed[app.start : stop] > 0)[0]
    seal = app.start + int(hit[0]) if hit.size else None
    free = slice(app.start, seal if seal is not None else app.stop)
    err = (r - ref)[free]
    err = err[np.isfinite(err)]
    window = r[app.start : stop]
    window = window[np.isfinite(window)]
    reach = float(np.max(window)) if window.size else math.nan
    top = float(ref[min(app.stop, t.n_samples - 1)])  # the reference one sample after the ramp
    free_stop = app.start + max(4, round(FREE_SHARE * (app.stop - app.start)))
    p_meas = np.min(np.asarray(log.measured["p_bar"], float)[: t.n_samples], axis=1)
    fit = fit_elongation(
        p_meas[app.start : free_stop], r[app.start : free_stop], float(t.pbar_bar[0])
    )
    return {
        "approach_rms_mm": float(1e3 * np.sqrt(np.mean(err**2))) if err.size else None,
        "reach_max_mm": 1e3 * reach if math.isfinite(reach) else None,
        "reach_short_mm": 1e3 * (top - reach) if math.isfinite(reach) else None,
        "seal_delay_s": None if seal is None else (seal - app.start) * t.dt_s,
        "dpbar_max_bar": float(np.max(np.asarray(info["elong_dpbar_bar"], float))),
        "slope_id_mm_per_bar": None if fit is None else 1e3 * fit[1],
        "r_lo_id_mm": None if fit is None else 1e3 * fit[0],
    }
