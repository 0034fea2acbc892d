"""Calibration of the mass estimator on the cell: two static holds, without and with the weighed
calibration load ``arm.load_mass_kg`` (the load the paper's carry is identified and learnt with).

Each hold is the pick pose raised by the seal lift (``pick_and_place.seal_lift_deg``, where the
cycle forms the estimate) under feedback for ``HOLD_S``; the mean of the estimator's β
regression (z, φ) over its last ``AVERAGE_S`` gives (c, b) by
:func:`softarm.control.mass_estimator.calibration`. The identified model's error, and so (c, b),
depends on p̄ (on the default twin c = 0.82 / 0.80 / 0.77 at p̄ = 1.0 / 1.1 / 1.2 bar), so the
pair of holds is run at each p̄ of :func:`pbar_levels`: the lowest and the highest p̄ the cycle
plans while the estimator is active (from the vacuum command to the carry's start, where the
estimate is held). The estimator interpolates (c, b) linearly in its applied p̄ between them.
Measurements only; stored as ``RUN/mass_calibration/calibration.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from softarm.pipeline.cell import Cell
from softarm.pipeline.errors import RunFailedError

HOLD_S = 2.0
AVERAGE_S = 1.0


def pbar_levels(cycle: Any) -> tuple[float, ...]:
    """The calibration's p̄ levels [bar]: min and max of the cycle's planned p̄ over the
    estimator's active window (the first vacuum-on sample to the carry's start); one level if
    they agree within 1 mbar. ``cycle`` is a :class:`softarm.tasks.cycle.Cycle`."""
    from softarm.backends.base import Vacuum

    t = cycle.trajectory
    on = [i for i, v in enumerate(cycle.vacuum) if v == Vacuum.ON]
    stop = t.phase("carry").start
    if not on or on[0] >= stop:
        raise RunFailedError("mass calibration: the cycle commands no vacuum before the carry")
    pbar = np.asarray(t.pbar_bar[on[0] : stop], float)
    lo, hi = float(pbar.min()), float(pbar.max())
    return (lo,) if hi - lo < 1e-3 else (lo, hi)


def _hold_regressions(
    cfg: Any, cell: Cell, model: Any, load_kg: float, pbar: float, repeats: int
) -> list[tuple[float, float]]:
    """Mean (z_β, φ_β) of the uncalibrated estimator over the end of each of ``repeats``
    holds with ``load_kg`` at p̄ = ``pbar`` [bar], one backend, each hold its own trial (reset)."""
    from softarm.control import trajectories as tr
    from softarm.runner import run
    from softarm.tasks import track_experiment as te
    from softarm.tasks.tracking import TrackingPolicy, start_setpoints

    pp, dt = cfg.pick_and_place, cfg.timing.outer_dt_s
    beta = pp.pick_beta_deg + pp.seal_lift_deg  # where the estimate is formed: the lifted pick
    traj = tr.hold(HOLD_S, pp.pick_alpha_deg, beta, pbar, load_kg, name="h", dt_s=dt)
    backend = cell.backend(load_kg=load_kg)
    out = []
    try:
        fb = te.feedback_config(cfg, model)
        sp = start_setpoints(model, traj)
        for _ in range(repeats):
            pol = TrackingPolicy(model, fb, traj, None, None, cfg.safety.max_pressure_bar)
            log = run(backend, pol, traj.n_samples, sp, cfg.learning.settle_s, None)
            out.append(_mean_regression(model, log, traj.n_samples, pbar, dt))
    finally:
        backend.close()
    return out


def _mean_regression(
    model: Any, log: Any, n_samples: int, pbar: float, dt: float
) -> tuple[float, float]:
    """Mean (z_β, φ_β) of a fresh, uncalibrated estimator over the last ``AVERAGE_S`` of a
    hold (sample period ``dt`` [s])."""
    from softarm.control.mass_estimator import MassEstimator, MassEstimatorConfig

    # the regressor of a load hanging on the arm all along (F[s φ] = F φ): no hold-off, so no
    # transition window either
    est = MassEstimator(model, MassEstimatorConfig(dt_s=dt, holdoff_s=0.0), (0.0, 1.0))
    est.on_seal()
    zs, ps = [], []
    th: tuple[float, float] | None = None
    for k in range(n_samples):
        frame = (float(log.measured["alpha_rad"][k]), float(log.measured["beta_rad"][k]))
        p_bar = np.asarray(log.measured["p_bar"][k], float)
        if all(np.isfinite(frame)):
            th = frame  # an invalid frame holds the last valid one, as the estimator does
        if th is None or not np.all(np.isfinite(p_bar)):
            continue
        z, phi, _ = est.regressors(th, p_bar, pbar)
        zs.append(z[1])
        ps.append(phi[1])
    n = round(AVERAGE_S / dt)
    return float(np.nanmean(zs[-n:])), float(np.nanmean(ps[-n:]))


def calibrate(cfg: Any, cell: Cell, model: Any, out_dir: Path, cycle: Any) -> dict[str, Any]:
    """Run ``calibration_repeats`` pairs of holds at each of :func:`pbar_levels` (``cycle``),
    write and return ``{"gain", "bias_nm", "load_kg", "pbar_bar", "gains", "biases_nm",
    "repeats", "gain_stderr", "bias_stderr_nm"}``: per level the mean (c, b) over the pairs
    and its standard error (the pairs' spread / √n); ``gain``/``bias_nm`` those of the lowest
    level.

    Pair j is the j-th hold without and with the load (each hold a trial of its own, reset
    from rest): on the arm each trial has its own actuation-gain drift and, on the twin, the
    mounted load its per-trial spread (``twin.disturbances.load_mass_rel``), so one pair alone
    can put every later estimate several per cent off; the mean of n pairs has 1/√n of it.
    """
    from softarm.control.mass_estimator import calibration
    from softarm.results import write_json

    m = cfg.arm.load_mass_kg
    n = cfg.pick_and_place.mass_estimation.calibration_repeats
    levels = pbar_levels(cycle)
    gains, biases, g_se, b_se = [], [], [], []
    for pb in levels:
        r0 = _hold_regressions(cfg, cell, model, 0.0, pb, n)
        r1 = _hold_regressions(cfg, cell, model, m, pb, n)
        try:
            pairs = np.array(
                [calibration(z0, z1, phi, m) for (z0, phi), (z1, _) in zip(r0, r1, strict=True)]
            )
        except ValueError as exc:  # e.g. no valid frame in a hold: no calibration, no NaN
            raise RunFailedError(f"mass calibration at p̄ {pb:.3f} bar: {exc}") from exc
        gains.append(float(pairs[:, 0].mean()))
        biases.append(float(pairs[:, 1].mean()))
        se = pairs.std(axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.full(2, np.nan)
        g_se.append(float(se[0]))
        b_se.append(float(se[1]))
    res = {
        "gain": gains[0],
        "bias_nm": biases[0],
        "load_kg": m,
        "pbar_bar": list(levels),
        "gains": gains,
        "biases_nm": biases,
        "repeats": n,
        "gain_stderr": g_se,
        "bias_stderr_nm": b_se,
    }
    write_json(out_dir / "calibration.json", res)
    return res


def load_calibration(run_dir: Path) -> dict[str, Any] | None:
    """The calibration stored in ``run_dir`` (None if there is none)."""
    import json

    p = run_dir / "mass_calibration" / "calibration.json"
    return json.loads(p.read_text()) if p.is_file() else None
