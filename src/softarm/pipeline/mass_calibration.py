"""Calibration of the mass estimator on the cell: two static holds, without and with the weighed
calibration load ``arm.load_mass_kg`` (the load the paper's carry is identified and learnt with).

Each hold is the pick pose raised by the seal lift (``pick_and_place.seal_lift_deg``, where the
cycle forms the estimate) at p̄_lo under feedback for ``HOLD_S``; the mean of the estimator's
β regression (z, φ) over its last ``AVERAGE_S`` gives (c, b) by
:func:`softarm.control.mass_estimator.calibration`. Measurements only; stored as
``RUN/mass_calibration/calibration.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from softarm.pipeline.cell import Cell
from softarm.pipeline.errors import RunFailedError

HOLD_S = 2.0
AVERAGE_S = 1.0


def _hold_regression(cfg: Any, cell: Cell, model: Any, load_kg: float) -> tuple[float, float]:
    """Mean (z_β, φ_β) of the uncalibrated estimator over the end of a hold with ``load_kg``."""
    from softarm.control import trajectories as tr
    from softarm.control.mass_estimator import MassEstimator, MassEstimatorConfig
    from softarm.runner import run
    from softarm.tasks import track_experiment as te
    from softarm.tasks.tracking import TrackingPolicy, start_setpoints

    pp, dt = cfg.pick_and_place, cfg.timing.outer_dt_s
    lo = cfg.arm.pbar_range_bar[0]
    beta = pp.pick_beta_deg + pp.seal_lift_deg  # where the estimate is formed: the lifted pick
    traj = tr.hold(HOLD_S, pp.pick_alpha_deg, beta, lo, load_kg, name="h", dt_s=dt)
    backend = cell.backend(load_kg=load_kg)
    try:
        fb = te.feedback_config(cfg, model)
        pol = TrackingPolicy(model, fb, traj, None, None, cfg.safety.max_pressure_bar)
        sp = start_setpoints(model, traj)
        log = run(backend, pol, traj.n_samples, sp, cfg.learning.settle_s, None)
    finally:
        backend.close()
    est = MassEstimator(model, MassEstimatorConfig(dt_s=dt), (0.0, 1.0))
    est.on_seal()  # the regressor of a load hanging on the arm all along (F[s φ] = F φ)
    zs, ps = [], []
    th: tuple[float, float] | None = None
    for k in range(traj.n_samples):
        frame = (float(log.measured["alpha_rad"][k]), float(log.measured["beta_rad"][k]))
        p_bar = np.asarray(log.measured["p_bar"][k], float)
        if all(np.isfinite(frame)):
            th = frame  # an invalid frame holds the last valid one, as the estimator does
        if th is None or not np.all(np.isfinite(p_bar)):
            continue
        z, phi, _ = est.regressors(th, p_bar, lo)
        zs.append(z[1])
        ps.append(phi[1])
    n = round(AVERAGE_S / dt)
    return float(np.nanmean(zs[-n:])), float(np.nanmean(ps[-n:]))


def calibrate(cfg: Any, cell: Cell, model: Any, out_dir: Path) -> dict[str, float]:
    """Run both holds, write and return ``{"gain", "bias_nm", "load_kg"}``."""
    from softarm.control.mass_estimator import calibration
    from softarm.results import write_json

    m = cfg.arm.load_mass_kg
    z0, phi = _hold_regression(cfg, cell, model, 0.0)
    z1, _ = _hold_regression(cfg, cell, model, m)
    try:
        gain, bias = calibration(z0, z1, phi, m)
    except ValueError as exc:  # e.g. no valid frame in a hold: no calibration, no silent NaN
        raise RunFailedError(f"mass calibration: {exc}") from exc
    res = {"gain": gain, "bias_nm": bias, "load_kg": m}
    write_json(out_dir / "calibration.json", res)
    return res


def load_calibration(run_dir: Path) -> dict[str, float] | None:
    """The calibration stored in ``run_dir`` (None if there is none)."""
    import json

    p = run_dir / "mass_calibration" / "calibration.json"
    return json.loads(p.read_text()) if p.is_file() else None
