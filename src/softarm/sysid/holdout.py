"""Hold-out check: measured frequency points against a model's prediction."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.model.params import Axis
from softarm.sysid.estimator import FrequencyPoint


def holdout_comparison(
    points: dict[Axis, list[FrequencyPoint]],
    frf: Callable[[Axis, NDArray[np.float64]], NDArray[np.complex128]],
    frf_samples: Callable[[Axis, NDArray[np.float64]], NDArray[np.complex128]] | None = None,
) -> dict[str, Any]:
    r"""Compare measured points with a model's prediction, per axis.

    Relative error :math:`e_k = |\hat G_k - G(i\omega_k)| / |G(i\omega_k)|`; the measurement's
    own relative uncertainty :math:`2\sigma_k / |\hat G_k|` (σ the complex standard deviation);
    with ``frf_samples`` (Monte-Carlo draws of the model, shape (n_draws, n_freq)) the model's
    2σ relative spread :math:`2\,\mathrm{std}_{draws}|G - \bar G| / |G|` as well.
    """
    out: dict[str, Any] = {"axes": {}}
    worst = 0.0
    for ax, pts in points.items():
        f = np.array([p.freq_hz for p in pts])
        g = np.array([p.G for p in pts])
        sd = np.sqrt(np.array([p.var for p in pts]))
        gm = frf(ax, f)
        rel = np.abs(g - gm) / np.abs(gm)
        entry: dict[str, Any] = {
            "freq_hz": f.tolist(),
            "rel_error": rel.tolist(),
            "meas_2sigma_rel": (2 * sd / np.abs(g)).tolist(),
            "max_rel_error": float(np.max(rel)),
            "median_rel_error": float(np.median(rel)),
            "max_phase_error_deg": float(np.max(np.abs(np.degrees(np.angle(g / gm))))),
        }
        if frf_samples is not None:
            draws = frf_samples(ax, f)
            spread = np.sqrt(np.mean(np.abs(draws - gm) ** 2, axis=0))
            entry["model_2sigma_rel"] = (2 * spread / np.abs(gm)).tolist()
            tot = np.hypot(2 * sd / np.abs(g), 2 * spread / np.abs(gm))
            entry["fraction_within_2sigma"] = float(np.mean(rel <= tot))
        worst = max(worst, entry["max_rel_error"])
        out["axes"][ax] = entry
    out["max_rel_error"] = worst
    return out
