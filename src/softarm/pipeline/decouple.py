"""Step: the decoupling experiment (paper Sec. III-C, Fig. 3) on any cell."""

from __future__ import annotations

from typing import Any

from softarm.pipeline.cell import Cell, StepResult


def decouple(cfg: Any, cell: Cell, seed: int = 0) -> StepResult:
    """Open-loop Lissajous inputs in (Δp_α, Δp_β) at fixed p̄ (``experiments.lissajous``).

    Returns the cross-coupling and repeatability metrics (:mod:`softarm.experiments.lissajous`),
    the signals and the figures ``lissajous`` (paper Fig. 3) and ``signals``.
    """
    from softarm.allocation import BellowsGeometry
    from softarm.experiments.lissajous import run_lissajous
    from softarm.plots import lissajous_figure, time_series_figure

    backend = cell.backend()
    try:
        log, metrics, sig = run_lissajous(
            backend,
            cfg.experiments.lissajous,
            observer=cell.observer(backend),
            geometry=BellowsGeometry(cfg.arm.bellows_angles_deg),
        )
    finally:
        backend.close()
    steps = round(sig.period_s * backend.clock.outer_rate_hz)
    figures = {
        "lissajous": lissajous_figure(log, metrics, steps),
        "signals": time_series_figure(log, "Lissajous experiment"),
    }
    metrics = {k: v for k, v in metrics.items() if k != "paths_deg"}
    signals = {"signals": (log, {"experiment": "lissajous", "seed": seed})}
    return StepResult("lissajous", metrics, signals, figures)
