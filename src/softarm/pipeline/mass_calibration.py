"""Calibration of the mass estimator on the cell: static holds without and with the weighed
calibration load ``arm.load_mass_kg`` (the load the paper's carry is identified and learnt with).

Each hold is the pick pose raised by the seal lift (``pick_and_place.seal_lift_deg``, where the
cycle forms the estimate) under feedback for ``HOLD_S``; the mean of the estimator's β
regression (z, φ) over its last ``AVERAGE_S`` gives (c, b) by
:func:`softarm.control.mass_estimator.calibration`. The identified model's error, and so (c, b),
depends on p̄ (on the default twin c = 0.82 / 0.80 / 0.77 at p̄ = 1.0 / 1.1 / 1.2 bar), so the
holds are run at each p̄ of :func:`pbar_levels`: the lowest and the highest p̄ the cycle plans
while the estimator is active (from the vacuum command to the carry's start, where the estimate
is held). The estimator interpolates (c, b) linearly in its applied p̄ between them. Each hold
is a trial of its own, with its own actuation-gain drift (and on the twin the mounted load's
per-trial spread), so pairs of holds are repeated until the standard error of the mean gain is
``pick_and_place.mass_estimation.calibration_stderr_rel`` of it. Measurements only; stored as
``RUN/mass_calibration/calibration.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softarm.pipeline.cell import Cell
from softarm.pipeline.errors import RunFailedError

HOLD_S = 2.0
AVERAGE_S = 1.0
MIN_PAIRS = 8  # fewest pairs whose spread gives a standard error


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


class _Holds:
    """Static holds with ``load_kg`` at p̄ = ``pbar`` [bar] on one backend: each
    :meth:`next` is a trial of its own (reset from rest) and returns the mean (z_β, φ_β, z_α) of
    the uncalibrated estimator over the end of the hold."""

    def __init__(self, cfg: Any, cell: Cell, model: Any, load_kg: float, pbar: float) -> None:
        from softarm.control import trajectories as tr
        from softarm.tasks import track_experiment as te
        from softarm.tasks.tracking import start_setpoints

        pp = cfg.pick_and_place
        self.cfg, self.model, self.pbar, self.dt = cfg, model, pbar, cfg.timing.outer_dt_s
        beta = pp.pick_beta_deg + pp.seal_lift_deg  # where the estimate is formed: lifted pick
        self.traj = tr.hold(HOLD_S, pp.pick_alpha_deg, beta, pbar, load_kg, name="h", dt_s=self.dt)
        self.fb = te.feedback_config(cfg, model)
        # the stated placement and orientation (arm.*), through the controller's settings
        self.sp = start_setpoints(model, self.traj, self.fb)
        self.backend = cell.backend(load_kg=load_kg)

    def next(self) -> tuple[float, float, float]:
        from softarm.runner import run
        from softarm.tasks.tracking import TrackingPolicy

        c, t = self.cfg, self.traj
        pol = TrackingPolicy(self.model, self.fb, t, None, None, c.safety.max_pressure_bar)
        log = run(self.backend, pol, t.n_samples, self.sp, c.learning.settle_s, None)
        return _mean_regression(self.model, log, t.n_samples, self.pbar, self.dt, self.fb.bellows)

    def close(self) -> None:
        self.backend.close()


def _pairs(cfg: Any, cell: Cell, model: Any, pbar: float) -> NDArray[np.float64]:
    """(c_j, b_j, z_α of hold 0, z_α of hold 1) of hold pairs j at p̄ = ``pbar`` until the
    standard error of the mean gain is at most ``calibration_stderr_rel`` of it (at least
    ``MIN_PAIRS``, at most ``calibration_pairs_max`` pairs)."""
    from softarm.control.mass_estimator import calibration

    me, m = cfg.pick_and_place.mass_estimation, cfg.arm.load_mass_kg
    lo, hi = min(MIN_PAIRS, me.calibration_pairs_max), me.calibration_pairs_max
    h0 = _Holds(cfg, cell, model, 0.0, pbar)
    h1 = _Holds(cfg, cell, model, m, pbar)
    pairs: list[tuple[float, float, float, float]] = []
    try:
        while len(pairs) < hi:
            (z0, phi, za0), (z1, _, za1) = h0.next(), h1.next()
            try:
                pairs.append((*calibration(z0, z1, phi, m), za0, za1))
            except ValueError as exc:  # e.g. no valid frame in a hold: no calibration, no NaN
                raise RunFailedError(f"mass calibration at p̄ {pbar:.3f} bar: {exc}") from exc
            c = np.array(pairs)[:, 0]
            if len(c) < max(lo, 2):  # a standard error needs two pairs
                continue
            if c.std(ddof=1) / np.sqrt(len(c)) <= me.calibration_stderr_rel * abs(c.mean()):
                break
    finally:
        h0.close()
        h1.close()
    return np.array(pairs)


def _mean_regression(
    model: Any, log: Any, n_samples: int, pbar: float, dt: float, geometry: Any = None
) -> tuple[float, float, float]:
    """Mean (z_β, φ_β, z_α) [N·m, N·m/kg, N·m] of a fresh, uncalibrated estimator over the
    last ``AVERAGE_S`` of a hold (sample period ``dt`` [s], applied p̄ ``pbar`` [bar]);
    ``geometry`` the stated bellows placement (:class:`softarm.allocation.BellowsGeometry`,
    default the paper's) through which the measured pressures become Δp."""
    from softarm.control.mass_estimator import MassEstimator, MassEstimatorConfig

    # the regressor of a load hanging on the arm all along (F[s φ] = F φ): no hold-off, so no
    # transition window either
    est = MassEstimator(model, MassEstimatorConfig(dt_s=dt, holdoff_s=0.0), (0.0, 1.0), geometry)
    est.on_seal()
    zs, ps, za = [], [], []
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
        za.append(z[0])
    n = round(AVERAGE_S / dt)
    return float(np.nanmean(zs[-n:])), float(np.nanmean(ps[-n:])), float(np.nanmean(za[-n:]))


def calibrate(cfg: Any, cell: Cell, model: Any, out_dir: Path, cycle: Any) -> dict[str, Any]:
    """Calibrate at each of :func:`pbar_levels` (``cycle``) from hold pairs (:func:`_pairs`),
    write and return ``{"gain", "bias_nm", "load_kg", "pbar_bar", "gains", "biases_nm",
    "pairs", "gain_stderr", "bias_stderr_nm", "alpha_biases_nm", "alpha_slopes_nm_kg",
    "alpha_bias_stderr_nm", "alpha_slope_stderr_nm_kg"}``: per level the mean (c, b)
    over its pairs, their number and the standard errors (the pairs' spread / √n), and the α
    balance: b_α, the mean z_α of the holds without load, and s_α, its change per kg of load
    (the mean difference of the pairs' z_α over the calibration load), the reference of the
    per-trial gain tare (:mod:`softarm.control.mass_estimator`); ``gain``/``bias_nm`` those of
    the lowest level.

    Pair j is the j-th hold without and the j-th with the load, each a trial of its own: on the
    arm each trial has its own actuation-gain drift and, on the twin, the mounted load its
    per-trial spread (``twin.disturbances.load_mass_rel``), so one pair alone can put every
    later estimate several per cent off (7 % on a campaign cell); the mean of n pairs has 1/√n
    of it, and the pairs' own spread says how many are needed.
    """
    from softarm.results import write_json

    levels = pbar_levels(cycle)
    gains, biases, g_se, b_se, n = [], [], [], [], []
    b_alpha, s_alpha, ba_se, sa_se = [], [], [], []
    for pb in levels:
        pairs = _pairs(cfg, cell, model, pb)
        k = len(pairs)
        se = pairs[:, :2].std(axis=0, ddof=1) / np.sqrt(k) if k > 1 else np.full(2, np.nan)
        ds = (pairs[:, 3] - pairs[:, 2]) / cfg.arm.load_mass_kg
        b_alpha.append(float(pairs[:, 2].mean()))
        s_alpha.append(float(ds.mean()))
        ba_se.append(float(pairs[:, 2].std(ddof=1) / np.sqrt(k)) if k > 1 else float("nan"))
        sa_se.append(float(ds.std(ddof=1) / np.sqrt(k)) if k > 1 else float("nan"))
        gains.append(float(pairs[:, 0].mean()))
        biases.append(float(pairs[:, 1].mean()))
        g_se.append(float(se[0]))
        b_se.append(float(se[1]))
        n.append(k)
    res = {
        "gain": gains[0],
        "bias_nm": biases[0],
        "load_kg": cfg.arm.load_mass_kg,
        "pbar_bar": list(levels),
        "gains": gains,
        "biases_nm": biases,
        "pairs": n,
        "gain_stderr": g_se,
        "bias_stderr_nm": b_se,
        "alpha_biases_nm": b_alpha,
        "alpha_slopes_nm_kg": s_alpha,
        "alpha_bias_stderr_nm": ba_se,
        "alpha_slope_stderr_nm_kg": sa_se,
    }
    write_json(out_dir / "calibration.json", res)
    return res


def load_calibration(run_dir: Path) -> dict[str, Any] | None:
    """The calibration stored in ``run_dir`` (None if there is none)."""
    import json

    p = run_dir / "mass_calibration" / "calibration.json"
    return json.loads(p.read_text()) if p.is_file() else None
