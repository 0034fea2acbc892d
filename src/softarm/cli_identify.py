"""Commands ``softarm identify`` and ``softarm model frf`` (paper Sec. IV).

``identify`` runs the stepped-sine experiment on the built-in twin (or reads the user's recorded
CSV files with ``--data``), identifies the LPV model and writes ``model.json``, ``metrics.json``,
the data, and the figures of paper Figs. 4 and 5. On the twin a fresh stepped-sine measurement at
``experiments.identification.holdout_pbar_bar`` (not a fitted level) checks the model's
prediction. ``model frf`` prints a model's frequency response from Δp [bar] to angle [rad].
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from numpy.typing import NDArray

from softarm.cli_common import (
    ConfigOpt,
    ForceOpt,
    OutOpt,
    RunFailedError,
    SeedOpt,
    SetOpt,
    UserError,
    echo_metrics,
    finish_run,
    guarded,
    setup_run,
)
from softarm.model.lpv import PARAM_UNITS, LPVModel, ModelFileError
from softarm.model.params import AXES, Axis, AxisParams
from softarm.sysid.holdout import holdout_comparison
from softarm.sysid.pipeline import IdentificationResult

DataOpt = Annotated[
    list[Path] | None,
    typer.Option("--data", help="Recorded CSV file(s) to identify from (no twin involved)."),
]


def register(app: typer.Typer) -> None:
    """Add ``identify`` and the ``model`` group to the application."""
    app.command("identify")(identify)
    model_app = typer.Typer(help="Inspect identified LPV models.", no_args_is_help=True)
    model_app.command("frf")(model_frf)
    app.add_typer(model_app, name="model")


def identify(
    data: DataOpt = None,
    out: OutOpt = Path("runs/identify"),
    force: ForceOpt = False,
    seed: SeedOpt = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Stepped-sine identification of the LPV model (paper Sec. IV, Figs. 4-5): on the twin, or
    from recorded CSV files with --data; writes model.json, metrics.json, data and figures."""
    guarded(lambda: _identify(data, out, force, seed, config, set_))


def _identify(
    data: list[Path] | None, out: Path, force: bool, seed: int, config: Path | None,
    set_: list[str] | None,
) -> None:  # fmt: skip
    cfg, run_dir = setup_run(out, force, seed, config, set_)
    _, metrics = run_identification(cfg, seed, run_dir, data)
    finish_run(run_dir)
    typer.echo(f"identify: wrote {run_dir}")
    keys = ["identification_seconds", "experiment_simulated_seconds", "holdout_frf_max_rel_error"]
    echo_metrics(metrics, [*keys, "holdout_frf_max_rel_error_fitted_band"])
    for ax in AXES:
        a = metrics["axes"][ax]
        typer.echo(f"  {ax}: resonance_hz {a['resonance_hz']} (increasing: "
                   f"{a['resonance_increasing']}), k R² {a['k_linear_r2']:.4f}")  # fmt: skip


def identify_on_twin(cfg: Any, seed: int, run_dir: Path) -> LPVModel:
    """The default identification on the built-in twin into ``run_dir`` (created if needed);
    used by the commands that identify first when no ``--model`` is given."""
    from softarm.results import prepare_run_dir

    model, _ = run_identification(cfg, seed, prepare_run_dir(run_dir, force=True))
    return model


def run_identification(
    cfg: Any, seed: int, run_dir: Path, data: list[Path] | None = None
) -> tuple[LPVModel, dict[str, Any]]:
    """Identify the LPV model (twin experiment, or the CSV ``data`` files) into ``run_dir``:
    model.json, metrics.json, data, figures. Returns the model and the metrics."""
    from softarm.experiments import stepped_sine as ss
    from softarm.plots import save_figure
    from softarm.sysid.csvdata import DataFileError, load_csv, write_csv
    from softarm.sysid.pipeline import identify as run_identify
    from softarm.sysid.plots import bode_figure, params_figure

    ident, arm = cfg.experiments.identification, cfg.arm
    fs = float(cfg.timing.outer_rate_hz)
    t_start = time.perf_counter()
    backend: Any = None
    rec = None
    if data:
        segments = []
        for path in data:
            try:
                segments += load_csv(path)
            except DataFileError as exc:
                raise UserError(str(exc)) from None
        source: dict[str, Any] = {"kind": "data", "files": [str(p) for p in data]}
    else:
        from softarm.backends.sim import SimBackend
        from softarm.results import save_signals
        from softarm.runner import sim_observer

        try:
            levels = ss.pbar_levels(ident, arm)
            total = ss.planned_steps(ident, fs, len(levels))
        except ValueError as exc:
            raise UserError(str(exc)) from None
        backend = SimBackend(cfg, seed=seed)
        with ss.progress_bar(total, "identify: stepped sine") as adv:
            rec = _guard_run(lambda: ss.run_stepped_sine(
                backend, ident, arm, cfg.safety, levels, observer=sim_observer(backend),
                advance=adv))  # fmt: skip
        segments = rec.segments
        write_csv(run_dir / "data.csv", segments)
        save_signals(run_dir / "signals.h5", rec.combined_log(), {"experiment": "identify"})
        source = {"kind": "twin", "seed": seed, "pbar_levels_bar": list(levels)}
    t_exp = time.perf_counter()
    kw = ss.estimate_kwargs(ident, fs)
    try:
        result = run_identify(segments, arm.link_mass_kg, arm.radius_m, max_degree=ident.max_degree,
                              **kw)  # fmt: skip
    except ValueError as exc:
        raise UserError(f"identification failed: {exc}") from None
    if result.model is None:
        raise UserError(
            "identification needs both axes with >= 3 frequencies at >= 2 p̄ levels; the data has "
            + ", ".join(f"{ax}: {len(result.fits[ax])} level(s)" for ax in AXES)
        )
    model = LPVModel(**{**result.model.__dict__, "metadata": {**result.model.metadata,
                     "source": source, "estimator": {k: v for k, v in kw.items()}}})  # fmt: skip
    t_ident = time.perf_counter()
    model.save(run_dir / "model.json")
    metrics = identification_metrics(result)
    metrics["source"] = source
    metrics["identification_seconds"] = t_ident - t_start
    metrics["wall_seconds"] = {"experiment": t_exp - t_start, "estimate_and_fit": t_ident - t_exp}
    if rec is not None:
        metrics["experiment_simulated_seconds"] = rec.simulated_s
        metrics["delay_check"] = _delay_check(rec.frame_ages_s, ident.delay_s)
        if ident.holdout_pbar_bar is not None:
            hp = ident.holdout_pbar_bar
            lo, hi = model.pbar_range_bar
            if not lo <= hp <= hi:
                raise UserError(f"experiments.identification.holdout_pbar_bar={hp} is outside the "
                                f"identified range [{lo}, {hi}] bar")  # fmt: skip
            t_h = time.perf_counter()
            n_hold = ss.planned_steps(ident, fs, 1, pilot=False)
            with ss.progress_bar(n_hold, "identify: hold-out") as adv:
                hold = _guard_run(lambda: ss.run_stepped_sine(
                    backend, ident, arm, cfg.safety, [hp], t0_s=0.0, advance=adv,
                    priors=lambda ax, pb: model.axis_params(ax, pb)))  # fmt: skip
            write_csv(run_dir / "holdout.csv", hold.segments)
            pts = {ax: hold.points[ax][hp] for ax in AXES}
            cmp = holdout_comparison(
                pts,
                lambda ax, f: model.frf(ax, f, hp),
                lambda ax, f: frf_draws(model, ax, f, hp, seed),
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
            metrics["holdout_frf_max_rel_error"] = cmp["max_rel_error"]
            metrics["holdout_frf_max_rel_error_fitted_band"] = cmp["max_rel_error_fitted_band"]
            metrics["holdout"] = cmp
            save_figure(holdout_figure(pts, model, hp), run_dir / "figures" / "holdout.png")
    for ax in AXES:
        save_figure(bode_figure(result, ax), run_dir / "figures" / f"bode_{ax}.png")
        save_figure(params_figure(result, ax), run_dir / "figures" / f"params_{ax}.png")
    from softarm.results import write_json

    write_json(run_dir / "metrics.json", metrics)
    return model, metrics


def _guard_run(fn: Any) -> Any:
    from softarm.experiments.stepped_sine import ExperimentAbortedError
    from softarm.runner import UnsafeCommandError

    try:
        return fn()
    except (ExperimentAbortedError, UnsafeCommandError) as exc:
        raise RunFailedError(str(exc)) from None
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _delay_check(ages: list[float], delay_s: float) -> dict[str, Any]:
    """Configured measurement delay against the frame ages the backend reported."""
    if not ages:
        return {"configured_s": delay_s, "measured_mean_s": None, "consistent": None}
    mean = float(np.mean(ages))
    # 1 ms: a phase error of 360°·f·1 ms = 4° at 12 Hz, about the scatter of the points there.
    return {"configured_s": delay_s, "measured_mean_s": mean, "measured_std_s": float(np.std(ages)),
            "consistent": bool(abs(mean - delay_s) <= 1e-3)}  # fmt: skip


def resonance_hz(p: AxisParams, jj: float) -> float:
    """Frequency of the peak of |G(i2πf)| [Hz] (NaN if the response has no interior peak)."""
    from softarm.sysid import lti

    f = np.geomspace(0.01, 200.0, 20000)
    mag = np.abs(lti.frf(p, jj, 2j * np.pi * f))
    i = int(np.argmax(mag))
    return float(f[i]) if 0 < i < f.size - 1 else math.nan


def identification_metrics(result: IdentificationResult) -> dict[str, Any]:
    """Fitted parameters per p̄ with std, degrees, resonances and the linearity of k(p̄)."""
    out: dict[str, Any] = {"inertia_kg_m2": result.inertia_kg_m2, "axes": {}}
    for ax in AXES:
        summ = result.summary[ax]
        levels = sorted(result.fits[ax])
        res = [resonance_hz(result.fits[ax][pb].params, result.inertia_kg_m2) for pb in levels]
        k = np.array([result.fits[ax][pb].params.k for pb in levels])
        pb = np.array(levels)
        coef = np.polyfit(pb, k, 1)
        ss_res = float(np.sum((k - np.polyval(coef, pb)) ** 2))
        ss_tot = float(np.sum((k - k.mean()) ** 2))
        out["axes"][ax] = {
            "levels": summ["levels"],
            "degrees": summ.get("degrees"),
            "warnings": summ.get("warnings", []),
            "model_error_rel": summ.get("model_error_rel"),
            "dropped_freq_hz": summ.get("dropped_freq_hz", []),
            "pbar_bar": levels,
            "resonance_hz": res,
            "resonance_increasing": bool(np.all(np.diff(res) > 0)),
            "k_linear_r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan,
            "k_line": {"slope_nm_rad_per_bar": float(coef[0]), "intercept_nm_rad": float(coef[1])},
            "units": PARAM_UNITS,
        }
    return out


def frf_draws(
    model: LPVModel, axis: Axis, f: NDArray[np.float64], pbar: float, seed: int, n: int = 400
) -> NDArray[np.complex128]:
    """Monte-Carlo draws of G(i2πf) from the polynomial coefficient covariances (each parameter
    drawn independently: cross-parameter correlations are not stored in the model)."""
    rng = np.random.default_rng(seed)
    am = model.axis(axis)
    vals: dict[str, NDArray[np.float64]] = {}
    for name in PARAM_UNITS:
        poly = getattr(am, name)
        c = np.array(poly.coeffs)
        cov = np.zeros((c.size, c.size)) if poly.cov is None else np.array(poly.cov)
        draws = rng.multivariate_normal(c, cov, size=n, method="eigh")
        vals[name] = np.asarray(np.polynomial.polynomial.polyval(pbar, draws.T), dtype=float)
    s = 2j * np.pi * np.asarray(f)[None, :]
    jj = model.inertia(0.0)
    eta, tt, d, k = (vals[n][:, None] for n in ("eta", "T", "d", "k"))
    return np.asarray(eta / ((tt * s + 1) * (jj * s**2 + d * s + k)), dtype=complex)


def holdout_figure(pts: dict[Axis, Any], model: LPVModel, pbar: float) -> Any:
    """Hold-out: measured points (±2σ) against the model's prediction, and the relative error."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 8), layout="constrained")
    axs = fig.subplots(3, 2, sharex=True)
    for j, ax in enumerate(AXES):
        f = np.array([p.freq_hz for p in pts[ax]])
        g = np.array([p.G for p in pts[ax]])
        sd = np.sqrt(np.array([p.var for p in pts[ax]]))
        fc = np.geomspace(f.min() / 1.2, f.max() * 1.2, 400)
        gc = model.frf(ax, fc, pbar)
        gm = model.frf(ax, f, pbar)
        axs[0, j].errorbar(f, np.abs(g), yerr=2 * sd / math.sqrt(2), fmt="o", ms=4, capsize=2,
                           label="measured ±2σ")  # fmt: skip
        axs[0, j].plot(fc, np.abs(gc), "-", label="LPV model")
        axs[0, j].set_yscale("log")
        axs[0, j].set_ylabel("|G| [rad/bar]")
        axs[0, j].set_title(f"G_{ax} hold-out at p̄ = {pbar:g} bar")
        axs[0, j].legend(fontsize=8)
        ph = np.degrees(np.unwrap(np.angle(g)))
        phc = np.degrees(np.unwrap(np.angle(gc)))
        axs[1, j].errorbar(f, ph, yerr=np.degrees(2 * sd / math.sqrt(2) / np.abs(g)), fmt="o",
                           ms=4, capsize=2)  # fmt: skip
        axs[1, j].plot(fc, phc, "-")
        axs[1, j].set_ylabel("phase [deg]")
        axs[2, j].plot(f, 100 * np.abs(g - gm) / np.abs(gm), "o-", label="|Ĝ − G| / |G|")
        axs[2, j].plot(f, 100 * 2 * sd / np.abs(g), "k--", lw=1, label="measurement 2σ")
        axs[2, j].set_yscale("log")
        axs[2, j].set_ylabel("relative error [%] (log)")
        axs[2, j].set_xlabel("frequency [Hz]")
        axs[2, j].legend(fontsize=8)
        for a in axs[:, j]:
            a.set_xscale("log")
            a.grid(True, which="both", alpha=0.3)
    return fig


def model_frf(
    model_file: Annotated[Path, typer.Argument(help="model.json written by softarm identify.")],
    axis: Annotated[str, typer.Option("--axis", help="alpha or beta.")] = "alpha",
    pbar: Annotated[float, typer.Option("--pbar", help="Stiffness level p̄ in bar.")] = 1.1,
    mass: Annotated[float, typer.Option("--mass", help="Load mass m in kg, >= 0.")] = 0.0,
    freq_hz: Annotated[
        str, typer.Option("--freq-hz", help="Comma-separated frequencies in Hz, each > 0.")
    ] = "1,2,5",
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Frequency response of an identified model from Δp in bar to angle in rad: magnitude in
    rad/bar and phase in degrees (continuous, 0 at DC)."""

    def go() -> None:
        try:
            model = LPVModel.load(model_file)
        except ModelFileError as exc:
            raise UserError(str(exc)) from None
        if axis not in AXES:
            raise UserError(f"--axis must be one of {', '.join(AXES)}, got {axis!r}")
        lo, hi = model.pbar_range_bar
        if not (math.isfinite(pbar) and lo <= pbar <= hi):
            raise UserError(f"--pbar {pbar} is outside the model's range [{lo}, {hi}] bar")
        if not (math.isfinite(mass) and 0 <= mass <= 100):
            raise UserError(f"--mass must be a load mass in [0, 100] kg, got {mass}")
        freqs = parse_freqs(freq_hz)
        try:
            p = model.axis_params(axis, pbar)  # type: ignore[arg-type]
        except ValueError as exc:
            raise UserError(str(exc)) from None
        jj = model.inertia(mass)
        w = 2 * np.pi * np.array(freqs)
        mag = np.abs(model.frf(axis, freqs, pbar, mass))  # type: ignore[arg-type]
        # Continuous phase of η/((Ts+1)(Js²+ds+k)) with η, T, d, k > 0: in (-270°, 0°].
        phase = -np.degrees(np.arctan(w * p.T) + np.arctan2(p.d * w, p.k - jj * w**2))
        if as_json:
            typer.echo(json.dumps({"freq_hz": freqs, "mag": mag.tolist(),
                                   "phase_deg": phase.tolist()}))  # fmt: skip
        else:
            typer.echo(f"G_{axis}(p̄={pbar:g} bar, m={mass:g} kg): freq [Hz], |G| [rad/bar], "
                       "phase [deg]")  # fmt: skip
            for f, m_, ph in zip(freqs, mag, phase, strict=True):
                typer.echo(f"  {f:10.4g}  {m_:12.5g}  {ph:9.3f}")

    guarded(go)


def parse_freqs(text: str) -> list[float]:
    """Parse ``F1,F2,...`` into finite positive frequencies [Hz] (UserError naming --freq-hz)."""
    out = []
    for part in text.split(","):
        try:
            v = float(part.strip())
        except ValueError:
            raise UserError(f"--freq-hz: {part.strip()!r} is not a number "
                            "(expected e.g. --freq-hz 0.5,1,2)") from None  # fmt: skip
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"--freq-hz: every frequency must be finite and > 0 Hz, got {v}")
        out.append(v)
    return out
