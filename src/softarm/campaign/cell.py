"""One campaign cell, run on a worker: its own run directory, then its row, written atomically.

A cell's directory ``DIR/cells/<study>/<variant>/seedK`` is a softarm run of its own (marker,
ledger, lock: :mod:`softarm.store`), opened by the worker that runs it. The cell is *finished*
when ``row.json`` is in it, written last (atomically) with the digest of the cell's definition;
a cell killed before that is resumed by the next attempt (the pipeline's stages and the trials
already in ``trials/manifest.jsonl`` are kept), so killing a worker loses no finished cell and
no finished trial.
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from softarm.campaign.spec import CellSpec, load_cell_config

ROW = "row.json"
CELLS = "cells"


def cell_dir(campaign_dir: Path, cell_id: str) -> Path:
    """The run directory of cell ``cell_id``."""
    return Path(campaign_dir) / CELLS / cell_id


def finished_row(run_dir: Path, digest: str | None = None) -> dict[str, Any] | None:
    """The row of a finished cell (None if unfinished, or finished with another definition)."""
    from softarm.store import read_json_object

    row = read_json_object(Path(run_dir) / ROW) if (Path(run_dir) / ROW).is_file() else None
    if row is None or (digest is not None and row.get("digest") != digest):
        return None
    return row


def warm_up() -> float:
    """Load (or compile) the twin's kernels in this process: one short reset and step [s]."""
    import numpy as np

    from softarm.backends.base import Command
    from softarm.sim.backend import SimBackend

    t0 = time.perf_counter()
    b = SimBackend(load_cell_config(None, []), seed=0)
    b.reset(np.full(3, 1.1), settle_s=0.02)
    b.step(Command(np.full(3, 1.1)))
    return time.perf_counter() - t0


def run_cell(cell: CellSpec, campaign_dir: str, replace: bool = False) -> dict[str, Any]:
    """Run (or resume) ``cell`` into its directory below ``campaign_dir``; returns its row.

    ``replace`` starts the cell afresh (its previous files, and only those softarm wrote, are
    deleted by the store). A finished cell with the same definition is returned as it is.
    """
    from softarm.pipeline.errors import RunFailedError, UserError
    from softarm.runner import UnsafeCommandError

    run_dir = cell_dir(Path(campaign_dir), cell.id)
    if not replace and (row := finished_row(run_dir, cell.digest())) is not None:
        return row
    sim = load_cell_config(cell.config, cell.overrides)
    t0 = time.perf_counter()
    with _open(run_dir, sim, cell, replace) as store:
        try:
            records, extra = _run(sim, cell, run_dir, Path(campaign_dir))
            status, error = "ok", None
        except (UserError, RunFailedError, UnsafeCommandError) as exc:
            records, extra, status, error = [], {}, "error", f"{type(exc).__name__}: {exc}"
        row = make_row(cell, records, status, error, time.perf_counter() - t0, extra)
        store.write_json(ROW, row)
        store.complete(status=status)
    return row


def _open(run_dir: Path, sim: Any, cell: CellSpec, replace: bool) -> Any:
    """The cell's run store: fresh, resumed (a killed attempt), or replaced (``replace``)."""
    from softarm.config import config_to_dict
    from softarm.results import provenance
    from softarm.store import CONFIG, RunDirError, open_run

    command = ["campaign", cell.id]
    kw: dict[str, Any] = {
        "config": config_to_dict(sim),
        "seed": cell.seed,
        "provenance": provenance(cell.seed, command),
        "command": command,
    }
    resume = (run_dir / CONFIG).is_file() and not replace
    try:
        return open_run(run_dir, resume=resume, force=not resume, **kw)
    except RunDirError:
        if not resume:
            raise
        return open_run(run_dir, force=True, **kw)  # settings changed: the old attempt goes


def _run(
    sim: Any, cell: CellSpec, run_dir: Path, campaign_dir: Path
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The cell's trial records and extra columns (learning and iteration 0, the source).

    The stack gets the stack's sections only (``sim.stack()``); the twin, the whole ``sim``.
    """
    from softarm import pipeline
    from softarm.results import read_manifest
    from softarm.sim.cell import TwinCell

    cfg, twin = sim.stack(), TwinCell(sim, seed=cell.seed)
    start: dict[str, Any] = {}
    label = None
    if cell.kind != "pipeline":  # from a learnt state: trials, or learning from it
        source = Path(cell.source) if cell.source else cell_dir(campaign_dir, str(cell.source_cell))
        label = cell.source_cell or f"run {source.name}"
        if cell.kind == "trials":
            return trials_from(cfg, twin, source, run_dir, cell.trials), {"source": label}
        model = source_model(source)
        cycle = pipeline.build_cycle(cfg, model)
        start = {"model": model, "initial": pipeline.resampled_correction(source, cycle)}
    m = pipeline.pick_and_place(
        cfg, twin, run_dir, trials=cell.trials, iterations=cell.iterations, seed=cell.seed,
        echo=lambda _msg: None, **start,
    )  # fmt: skip
    records = [r for r in read_manifest(run_dir / "trials" / "manifest.jsonl") if "trial" in r]
    extra = {
        "iteration0_success_rate": m.get("iteration0_success_rate"),
        "joint_iterations": m["learning"]["iterations"],
        "source": label,
    }
    return records[: cell.trials], extra


def source_model(source: Path) -> Any:
    """The model of run ``source``: ``identify/model.json``, else ``model.json``."""
    from softarm import pipeline

    model_file = source / "identify" / "model.json"
    if not model_file.is_file():
        model_file = source / "model.json"
    return pipeline.load_model(model_file, label="campaign source")


def trials_from(
    cfg: Any, twin: Any, source: Path, run_dir: Path, n_trials: int
) -> list[dict[str, Any]]:
    """``n_trials`` cycles on ``twin`` with the model and learnt correction of run ``source``.

    The model is :func:`source_model`; the correction, ``source/joint/learnt_correction.json``,
    is resampled phase by phase onto this config's cycle
    (:func:`softarm.pipeline.resampled_correction`) and stored as this cell's
    ``joint/learnt_correction.json``, so the trials are the pipeline's own trial stage
    (:func:`softarm.pipeline.run_trials`: trials already in ``trials/manifest.jsonl`` are kept,
    the arm's state restored). The source is recorded in ``source.json``. With an object of
    unknown mass (``pick_and_place.object_mass_prior_kg``) the source's mass calibration
    (``mass_calibration/calibration.json``, its measurement of the estimator's gain and bias)
    is copied too: without it the trials' mass estimates would be uncalibrated; and so is its
    measured landing residual (``joint/eject_landing.json``, :mod:`softarm.tasks.eject_landing`).
    The source's release-delay estimate (``joint/release_timing.json``,
    :mod:`softarm.pipeline.release`) is copied whenever it exists, so the trials use the learnt
    delay, fixed, as the source's own trials did.
    """
    from softarm import pipeline
    from softarm.model.params import AXES
    from softarm.pipeline.mass_calibration import load_calibration
    from softarm.store import write_json
    from softarm.tasks.cycle import mass_unknown

    model = source_model(source)
    cycle = pipeline.build_cycle(cfg, model)
    corr = pipeline.resampled_correction(source, cycle)
    write_json(run_dir / "source.json", {"run": str(source)})
    calibration = load_calibration(source)
    if mass_unknown(cfg) and calibration is not None:
        write_json(run_dir / "mass_calibration" / "calibration.json", calibration)
    landing = source / "joint" / "eject_landing.json"
    if mass_unknown(cfg) and landing.is_file():  # the measured landing residual goes along
        write_json(run_dir / "joint" / landing.name, json.loads(landing.read_text()))
    timing = source / "joint" / "release_timing.json"
    if timing.is_file():
        write_json(run_dir / "joint" / timing.name, json.loads(timing.read_text()))
    write_json(
        run_dir / "joint" / "learnt_correction.json",
        {"trial": None, **{a: [float(v) for v in corr[a]] for a in AXES}},
    )
    return pipeline.run_trials(cfg, twin, model, cycle, run_dir, "trials", n_trials)


def _axis(d: Any, axis: str) -> float | None:
    v = d.get(axis) if isinstance(d, dict) else None
    return None if v is None else float(v)


def make_row(
    cell: CellSpec,
    records: list[dict[str, Any]],
    status: str,
    error: str | None,
    seconds: float,
    extra: dict[str, Any],
) -> dict[str, Any]:
    """The cell's row of the results table (flat: one value per column)."""
    from softarm.tasks.pick_and_place import summarize

    s = summarize(records)
    worst = s["eject_max_error_deg_worst"] or {}
    mean = s["eject_max_error_deg_mean"] or {}
    post = s["post_eject_max_error_deg_worst"] or {}
    back = s["return_max_error_deg_worst"] or {}
    return {
        "cell": cell.id,
        "study": cell.study,
        "kind": cell.kind,
        "variant": cell.variant,
        "seed_index": cell.seed_index,
        "seed": cell.seed,
        "values": json.dumps(cell.values, sort_keys=True),
        "status": status,
        "error": error,
        "trials": s["trials"],
        "successes": s["successes"],
        "success_rate": s["success_rate"],
        "failures": json.dumps(s["failures"], sort_keys=True),
        "max_consecutive_successes": s["max_consecutive_successes"],
        "eject_max_error_deg_alpha_worst": _axis(worst, "alpha"),
        "eject_max_error_deg_beta_worst": _axis(worst, "beta"),
        "eject_max_error_deg_alpha_mean": _axis(mean, "alpha"),
        "eject_max_error_deg_beta_mean": _axis(mean, "beta"),
        "post_eject_max_error_deg_alpha_worst": _axis(post, "alpha"),
        "post_eject_max_error_deg_beta_worst": _axis(post, "beta"),
        "return_max_error_deg_alpha_worst": _axis(back, "alpha"),
        "return_max_error_deg_beta_worst": _axis(back, "beta"),
        "iteration0_success_rate": extra.get("iteration0_success_rate"),
        "joint_iterations": extra.get("joint_iterations"),
        "source": extra.get("source"),
        "seconds": seconds,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "digest": cell.digest(),
    }
