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


def _hold_regression(
    cfg: Any, cell: Cell, model: Any, load_kg: float, pbar: float
) -> tuple[float, float]:
    """Mean (z_β, φ_β) of the uncalibrated estimator over the end of a hold with ``load_kg``
    at p̄ = ``pbar`` [bar]."""
    from softarm.control import trajectories as tr
    from softarm.control.mass_estimator import MassEstimator, MassEstimatorConfig
    from softarm.runner import run
    from softarm.tasks import track_experiment as te
    from softarm.tasks.tracking import TrackingPolicy, start_setpoints

    pp, dt = cfg.pick_and_place, cfg.timing.outer_dt_s
    beta = pp.pick_beta_deg + pp.seal_lift_deg  # where the estimate is formed: the lifted pick
    traj = tr.hold(HOLD_S, pp.pick_alpha_deg, beta, pbar, load_kg, name="h", dt_s=dt)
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
        z, phi, _ = est.regressors(th, p_bar, pbar)
        zs.append(z[1])
        ps.append(phi[1])
    n = round(AVERAGE_S / dt)
    return float(np.nanmean(zs[-n:])), float(np.nanmean(ps[-n:]))


def calibrate(cfg: Any, cell: Cell, model: Any, out_dir: Path, cycle: Any) -> dict[str, Any]:
    """Run both holds at each of :func:`pbar_levels` (``cycle``), write and return
    ``{"gain", "bias_nm", "load_kg", "pbar_bar", "gains", "biases_nm"}``: the per-level
    (c, b) lists, and ``gain``/``bias_nm`` those of the lowest level."""
    from softarm.control.mass_estimator import calibration
    from softarm.results import write_json

    m = cfg.arm.load_mass_kg
    levels = pbar_levels(cycle)
    gains, biases = [], []
    for pb in levels:
        z0, phi = _hold_regression(cfg, cell, model, 0.0, pb)
        z1, _ = _hold_regression(cfg, cell, model, m, pb)
        try:
            gain, bias = calibration(z0, z1, phi, m)
        except ValueError as exc:  # e.g. no valid frame in a hold: no calibration, no NaN
            raise RunFailedError(f"mass calibration at p̄ {pb:.3f} bar: {exc}") from exc
        gains.append(gain)
        biases.append(bias)
    res = {
        "gain": gains[0],
        "bias_nm": biases[0],
        "load_kg": m,
        "pbar_bar": list(levels),
        "gains": gains,
        "biases_nm": biases,
    }
    write_json(out_dir / "calibration.json", res)
    return res


def load_calibration(run_dir: Path) -> dict[str, Any] | None:
    """The calibration stored in ``run_dir`` (None if there is none)."""
    import json

    p = run_dir / "mass_calibration" / "calibration.json"
    return json.loads(p.read_text()) if p.is_file() else None
