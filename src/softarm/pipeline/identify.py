"""Step: stepped-sine identification of the LPV model (paper Sec. IV, Figs. 4–5).

On a cell the stepped-sine experiment runs first (:mod:`softarm.experiments.stepped_sine`);
from recorded data the segments come from the user's CSV files. Either way the estimation,
curve fitting and LPV fit are :mod:`softarm.sysid`'s. On a cell a fresh measurement at
``experiments.identification.holdout_pbar_bar`` (not a fitted level) checks the model's
prediction.
"""

from __future__ import annotations

import math
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from softarm.model.lpv import LPVModel
from softarm.model.params import AXES
from softarm.pipeline.cell import Cell, StepResult
from softarm.pipeline.errors import RunFailedError, UserError
from softarm.pipeline.identify_report import (
    delay_check,
    frf_draws,
    holdout_figure,
    identification_metrics,
)
from softarm.progress import progress_bar
from softarm.sysid.delay import MIN_FREQUENCIES


def identify(
    cfg: Any,
    cell: Cell | None = None,
    seed: int = 0,
    data: list[Path] | None = None,
    rejected_dir: Path | None = None,
    accept_poor_fit: bool = False,
) -> StepResult:
    """Identify the LPV model on ``cell`` or from the CSV files ``data``.

    Returns a :class:`StepResult` whose ``value`` is the :class:`LPVModel`; its files are
    ``model.json`` and the data (``data.csv``, ``holdout.csv``, with their timing as ``#`` lines),
    its figures the Bode and parameter plots per axis and the hold-out comparison. The timing of
    recorded data comes from each file (:mod:`softarm.sysid.hold`); ``metrics["timing"]`` says
    what was used and why. ``metrics["quality"]`` is the quality gate's verdict
    (:mod:`softarm.sysid.quality`). A model that fails the plausibility gate
    (:mod:`softarm.model.plausibility`), or the quality gate unless ``accept_poor_fit``, is
    refused; with ``rejected_dir`` it is written there as ``model_rejected.json`` for inspection.

    Raises
    ------
    UserError
        Bad data, a design that does not fit the arm description, an implausible model or a
        quality ``fail`` (exit 2).
    RunFailedError
        The experiment was aborted (protective stop, exit 3).
    """
    from softarm.experiments import stepped_sine as ss
    from softarm.sysid.csvdata import write_csv

    if not data and cell is None:
        raise UserError("identify: give recorded data files or a cell to experiment on")
    ident = cfg.experiments.identification
    t0 = time.perf_counter()
    res = StepResult("identify", {})
    backend: Any = None
    timing: dict[str, Any] | None = None
    if data:
        segments, timing = _read_data(data, cfg.arm.pbar_range_bar, ident)
        check_data_coverage(segments, [str(p) for p in data], ident.transport_delay_s)
        source: dict[str, Any] = {"kind": "data", "files": [str(p) for p in data]}
        experiment = None
    else:
        assert cell is not None
        backend = cell.backend()
        experiment = _experiment(cfg, cell, backend)
        segments = experiment.segments
        res.files["data.csv"] = partial(write_csv, segments=segments, meta=twin_meta(cfg))
        res.signals["signals"] = (experiment.combined_log(), {"experiment": "identify"})
        source = {
            "kind": cell.kind,
            "seed": seed,
            "pbar_levels_bar": list(ss.pbar_levels(ident, cfg.arm)),
        }
    t_exp = time.perf_counter()
    model, result = _fit(cfg, segments, source, rejected_dir)
    quality = _quality(result, timing, model, rejected_dir, accept_poor_fit)
    res.value = model
    res.files["model.json"] = model.save
    m = identification_metrics(result)
    m.update(source=source, identification_seconds=time.perf_counter() - t0, quality=quality)
    if timing is not None:
        m["timing"] = timing
    m["wall_seconds"] = {"experiment": t_exp - t0, "estimate_and_fit": time.perf_counter() - t_exp}
    if experiment is not None:
        m["experiment_simulated_seconds"] = experiment.simulated_s
        m["delay_check"] = delay_check(experiment.frame_ages_s, ident.delay_s)
        if ident.holdout_pbar_bar is not None:
            _holdout(cfg, backend, model, result, seed, m, res)
    if backend is not None:
        backend.close()
    from softarm.sysid.plots import bode_figure, params_figure

    for ax in AXES:
        res.figures[f"bode_{ax}"] = bode_figure(result, ax)
        res.figures[f"params_{ax}"] = params_figure(result, ax)
    res.metrics = m
    return res


def twin_meta(cfg: Any) -> dict[str, float | None]:
    """The ``#`` timing lines of the twin's export: its outer-loop hold, its logging rate and
    the configured motion-capture latency (re-identifying the file applies the same corrections
    as the identification on the twin)."""
    fs = float(cfg.timing.outer_rate_hz)
    return {
        "sample_rate_hz": fs,
        "input_hold_hz": fs,
        "latency_s": float(cfg.experiments.identification.delay_s),
    }


def check_data_coverage(
    segments: list[Any], files: list[str], transport_delay_s: float | None
) -> None:
    """Recorded data cover what the fit needs, checked before it (numpy's messages otherwise):
    at least 2 p̄ levels per axis (each parameter is a polynomial in p̄) and, with the transport
    delay estimated, at least 4 distinct frequencies (:mod:`softarm.sysid.delay`).

    Raises
    ------
    UserError
        Naming what is needed, what the files have, and how to proceed.
    """
    where = files[0] if len(files) == 1 else f"the {len(files)} files"
    levels: dict[str, set[float]] = {ax: set() for ax in AXES}
    for seg in segments:
        for ax in seg.axes:
            levels[ax].add(round(float(seg.pbar_bar), 6))
    # an axis not excited at all is the "both axes" error after the fit (no fit is attempted)
    few = {ax: sorted(lv) for ax, lv in levels.items() if len(lv) == 1}
    if few:
        has = " and ".join(f"1 for {ax} ({lv[0]:g} bar)" for ax, lv in few.items())
        raise UserError(
            f"identification needs at least 2 p̄ levels (pbar_bar) for each axis, each parameter "
            f"being fitted as a polynomial in p̄; {where} has {has}: record the frequencies at "
            "another p̄ level"
        )
    freqs = sorted({float(seg.freq_hz) for seg in segments})
    if transport_delay_s is None and len(freqs) < MIN_FREQUENCIES:
        raise UserError(_delay_frequencies_text(where, freqs))


def _delay_frequencies_text(where: str, freqs: list[float]) -> str:
    listed = ", ".join(f"{f:g}" for f in freqs)
    return (
        f"estimating the transport delay needs at least {MIN_FREQUENCIES} distinct frequencies "
        f"(freq_hz); {where} has {len(freqs)} ({listed} Hz): record at least {MIN_FREQUENCIES}, "
        "or state the delay, "
        "e.g. --set experiments.identification.transport_delay_s=0 for an arm without one"
    )


def _read_data(
    data: list[Path], pbar_range: tuple[float, float], ident: Any
) -> tuple[list[Any], dict[str, Any]]:
    """Segments of every file, each carrying its file's timing, and the timing report."""
    import dataclasses

    from softarm.sysid.csvdata import DataFileError, read_csv
    from softarm.sysid.hold import resolve_timing

    override: dict[str, float | None] = {}
    if ident.data_input_hold_hz is not None:
        override["input_hold_hz"] = ident.data_input_hold_hz or None  # 0: continuous
    if ident.data_latency_s is not None:
        override["latency_s"] = ident.data_latency_s
    segments: list[Any] = []
    files, warnings = [], []
    for path in data:
        try:
            df = read_csv(path, pbar_range_bar=pbar_range)
        except DataFileError as exc:
            raise UserError(str(exc)) from None
        origin = {k: "config" for k in override}
        tm = resolve_timing(df.segments, {**df.meta, **override}, origin, name=str(path))
        unknown = [f"{path}: unknown metadata key {k} ignored" for k in df.unknown_keys]
        tm.warnings.extend(unknown)
        warnings += tm.warnings
        files.append({"file": str(path), **tm.as_dict()})
        segments += [dataclasses.replace(s, timing=(tm.zoh_rate_hz, tm.latency_s))
                     for s in df.segments]  # fmt: skip
    return segments, {"files": files, "warnings": warnings}


def _quality(
    result: Any,
    timing: dict[str, Any] | None,
    model: LPVModel,
    rejected_dir: Path | None,
    accept: bool,
) -> dict[str, Any]:
    """The quality verdict with the timing warnings; a ``fail`` is refused unless ``accept``."""
    q = dict(result.summary["quality"])
    extra = list(timing["warnings"]) if timing else []
    q["reasons"] = [*q["reasons"], *extra]
    q["levels"] = [*q["levels"], *(["warn"] * len(extra))]
    if extra and q["verdict"] == "ok":
        q["verdict"] = "warn"
    q["accepted_poor_fit"] = bool(accept and q["verdict"] == "fail")
    if q["verdict"] == "fail" and not accept:
        first = next(r for r, lv in zip(q["reasons"], q["levels"], strict=True) if lv == "fail")
        note = ""
        if rejected_dir is not None:
            model.save(rejected_dir / "model_rejected.json")
            note = f"; the model is in {rejected_dir / 'model_rejected.json'}"
        raise UserError(f"identification quality: fail: {first} (--accept-poor-fit keeps the "
                        f"model{note})")  # fmt: skip
    return q


def _experiment(cfg: Any, cell: Cell, backend: Any) -> Any:
    from softarm.experiments import stepped_sine as ss

    ident, arm = cfg.experiments.identification, cfg.arm
    try:
        levels = ss.pbar_levels(ident, arm)
        total = ss.planned_steps(ident, float(cfg.timing.outer_rate_hz), len(levels))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    with progress_bar(total, "identify: stepped sine") as adv:
        return guard_run(
            lambda: ss.run_stepped_sine(
                backend,
                ident,
                arm,
                cfg.safety,
                levels,
                observer=cell.observer(backend),
                advance=adv,
            )
        )


def _fit(
    cfg: Any, segments: list[Any], source: dict[str, Any], rejected_dir: Path | None
) -> tuple[LPVModel, Any]:
    from softarm.experiments import stepped_sine as ss
    from softarm.sysid.pipeline import identify as run_identify

    ident, arm = cfg.experiments.identification, cfg.arm
    kw = ss.estimate_kwargs(ident, float(cfg.timing.outer_rate_hz))
    lag = {"T_fixed": ident.T_fixed_s, "T_prior": ident.T_prior_s,
           "T_prior_rel_std": ident.T_prior_rel_std}  # fmt: skip
    from softarm.model.plausibility import ImplausibleModelError

    try:
        result = run_identify(
            segments, arm.link_mass_kg, arm.radius_m, max_degree=ident.max_degree,
            transport_delay_s=ident.transport_delay_s, **kw, **lag,
        )  # fmt: skip
    except ImplausibleModelError as exc:
        note = ""
        if exc.model is not None and rejected_dir is not None:
            exc.model.save(rejected_dir / "model_rejected.json")
            note = f" (the rejected model is in {rejected_dir / 'model_rejected.json'})"
        raise UserError(f"identification failed: {exc}{note}") from None
    except ValueError as exc:
        raise UserError(f"identification failed: {exc}") from None
    if result.model is None:
        raise UserError(
            "identification needs both axes with >= 3 frequencies at >= 2 p̄ levels; the data has "
            + ", ".join(f"{ax}: {len(result.fits[ax])} level(s)" for ax in AXES)
        )
    est = dict(kw)
    if source["kind"] == "data":  # each file's own timing replaced the twin's
        est.pop("zoh_rate_hz")
        est.pop("delay_s")
    if ident.T_fixed_s is not None or ident.T_prior_s is not None:
        est.update(lag)
    meta = {**result.model.metadata, "source": source, "estimator": est}
    # g is the arm description's (arm.gravity_m_s2), stored in model.json
    fields = {**result.model.__dict__, "metadata": meta, "gravity_m_s2": arm.gravity_m_s2}
    return LPVModel(**fields), result


def _holdout(
    cfg: Any,
    backend: Any,
    model: LPVModel,
    result: Any,
    seed: int,
    m: dict[str, Any],
    res: StepResult,
) -> None:
    """A fresh stepped sine at the hold-out p̄ against the model's prediction (into ``m``)."""
    from softarm.experiments import stepped_sine as ss
    from softarm.sysid.csvdata import write_csv
    from softarm.sysid.holdout import holdout_comparison

    ident = cfg.experiments.identification
    hp = ident.holdout_pbar_bar
    lo, hi = model.pbar_range_bar
    if not lo <= hp <= hi:
        raise UserError(
            f"experiments.identification.holdout_pbar_bar={hp} is outside the "
            f"identified range [{lo}, {hi}] bar"
        )
    t_h = time.perf_counter()
    n_hold = ss.planned_steps(ident, float(cfg.timing.outer_rate_hz), 1, pilot=False)
    with progress_bar(n_hold, "identify: hold-out") as adv:
        hold = guard_run(
            lambda: ss.run_stepped_sine(
                backend,
                ident,
                cfg.arm,
                cfg.safety,
                [hp],
                t0_s=0.0,
                advance=adv,
                priors=lambda ax, pb: model.axis_params(ax, pb),
                prior_delay_s=model.transport_delay_s + 2.0 * model.transport_delay_std_s,
            )
        )
    res.files["holdout.csv"] = partial(write_csv, segments=hold.segments, meta=twin_meta(cfg))
    pts = {ax: hold.points[ax][hp] for ax in AXES}
    cmp = holdout_comparison(
        pts, lambda ax, f: model.frf(ax, f, hp), lambda ax, f: frf_draws(model, ax, f, hp, seed)
    )
    cmp.update(
        pbar_bar=hp,
        pbar_in_fit=bool(hp in result.fits["alpha"]),
        simulated_seconds=hold.simulated_s,
        wall_seconds=time.perf_counter() - t_h,
    )
    band = []
    for ax in AXES:
        e = cmp["axes"][ax]
        sel = np.ones(len(e["freq_hz"]), dtype=bool)
        for fit in result.fits[ax].values():  # frequencies every level's fit used
            sel &= np.isin(np.round(e["freq_hz"], 9), np.round(fit.freq_hz, 9))
        e["in_fitted_band"] = sel.tolist()
        band += list(np.array(e["rel_error"])[sel])
    # Frequencies no level's fit used (trimmed: outside the model structure) excluded.
    cmp["max_rel_error_fitted_band"] = float(max(band)) if band else math.nan
    m["holdout_frf_max_rel_error"] = cmp["max_rel_error"]
    m["holdout_frf_max_rel_error_fitted_band"] = cmp["max_rel_error_fitted_band"]
    m["holdout"] = cmp
    res.figures["holdout"] = holdout_figure(pts, model, hp)


def guard_run(fn: Any) -> Any:
    """Run an experiment: an abort (protective stop) is a failed run, a bad design bad input."""
    from softarm.experiments.stepped_sine import ExperimentAbortedError
    from softarm.runner import UnsafeCommandError

    try:
        return fn()
    except (ExperimentAbortedError, UnsafeCommandError) as exc:
        raise RunFailedError(str(exc)) from None
    except ValueError as exc:
        raise UserError(str(exc)) from None


def model_or_identify(
    cfg: Any, cell: Cell, model_path: Path | None, run_dir: Path, seed: int = 0
) -> Any:
    """The model in ``model_path``, or a default identification on ``cell`` saved into
    ``run_dir/identify`` (and its model as ``run_dir/model.json``)."""
    from softarm.pipeline.cell import save_result

    if model_path is not None:
        return load_model(model_path)
    res = identify(cfg, cell, seed)
    save_result(res, run_dir / "identify")
    res.value.save(run_dir / "model.json")
    return res.value


def load_model(path: Path, label: str = "--model") -> Any:
    """An identified model from ``path`` (:class:`UserError` naming the file if unusable)."""
    from softarm.model.lpv import LPVModel, ModelFileError

    try:
        return LPVModel.load(path)
    except (OSError, ModelFileError) as exc:
        raise UserError(f"{label}: {exc}") from None
