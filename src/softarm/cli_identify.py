"""Commands ``softarm identify`` and ``softarm model frf`` (paper Sec. IV; thin callers).

``identify`` runs the stepped-sine experiment on the built-in twin (or reads the user's recorded
CSV files with ``--data``) through :func:`softarm.pipeline.identify` and writes ``model.json``,
``metrics.json``, the data and the figures of paper Figs. 4 and 5. ``model frf`` prints a
model's frequency response from Δp [bar] to angle [rad].
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from softarm.cli_common import RunOptions, UserError, echo_metrics, experiment, finish_run, guarded
from softarm.model.params import AXES

DataOpt = Annotated[
    list[Path] | None,
    typer.Option("--data", help="Recorded CSV file(s) to identify from (no twin involved)."),
]
AcceptPoorFitOpt = Annotated[
    bool,
    typer.Option(
        "--accept-poor-fit",
        help="Keep a model whose quality verdict is fail (written as model.json, exit 0).",
    ),
]


def register(app: typer.Typer) -> None:
    """Add ``identify`` and the ``model`` group to the application."""
    app.command("identify")(identify)
    model_app = typer.Typer(help="Inspect identified LPV models.", no_args_is_help=True)
    model_app.command("frf")(model_frf)
    app.add_typer(model_app, name="model")


@experiment("runs/identify")
def identify(
    run: RunOptions, data: DataOpt = None, accept_poor_fit: AcceptPoorFitOpt = False
) -> None:
    """Stepped-sine identification of the LPV model (paper Sec. IV, Figs. 4-5): on the twin, or
    from recorded CSV files with --data; writes model.json, metrics.json, data and figures. A
    quality verdict of fail exits 2 unless --accept-poor-fit."""
    from softarm import pipeline

    sim, run_dir = run.setup()
    cfg = sim.stack()
    cell = None if data else run.cell(sim)
    res = pipeline.identify(
        cfg, cell, run.seed, data, rejected_dir=run_dir, accept_poor_fit=accept_poor_fit
    )
    pipeline.save_result(res, run_dir)
    finish_run(run_dir)
    m = res.metrics
    q = m["quality"]
    for level, reason in zip(q["levels"], q["reasons"], strict=True):
        typer.echo(f"warning: identification quality ({level}): {reason}", err=True)
    typer.echo(f"identify: wrote {run_dir} (quality: {q['verdict']})")
    keys = ["identification_seconds", "experiment_simulated_seconds"]
    echo_metrics(m, [*keys, "holdout_frf_max_rel_error", "holdout_frf_max_rel_error_fitted_band"])
    for ax in AXES:
        a = m["axes"][ax]
        typer.echo(
            f"  {ax}: resonance_hz {a['resonance_hz']} (increasing: "
            f"{a['resonance_increasing']}), k R² {a['k_linear_r2']:.4f}"
        )


def model_frf(
    model_file: Annotated[Path, typer.Argument(help="model.json written by softarm identify.")],
    axis: Annotated[str, typer.Option("--axis", help="alpha or beta.")] = "alpha",
    pbar: Annotated[
        float | None,
        typer.Option("--pbar", help="Stiffness level p̄ in bar (default: mid-range of the model)."),
    ] = None,
    mass: Annotated[float, typer.Option("--mass", help="Load mass m in kg, >= 0.")] = 0.0,
    freq_hz: Annotated[
        str, typer.Option("--freq-hz", help="Comma-separated frequencies in Hz, each > 0.")
    ] = "1,2,5",
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Frequency response of an identified model from Δp in bar to angle in rad: magnitude in
    rad/bar and phase in degrees (continuous, 0 at DC)."""

    def go() -> None:
        from softarm.pipeline import load_model

        model = load_model(model_file, "model file")
        if axis not in AXES:
            raise UserError(f"--axis must be one of {', '.join(AXES)}, got {axis!r}")
        lo, hi = model.pbar_range_bar
        p_bar = 0.5 * (lo + hi) if pbar is None else pbar
        if not (math.isfinite(p_bar) and lo <= p_bar <= hi):
            raise UserError(f"--pbar {p_bar} is outside the model's range [{lo}, {hi}] bar")
        if not (math.isfinite(mass) and 0 <= mass <= 100):
            raise UserError(f"--mass must be a load mass in [0, 100] kg, got {mass}")
        freqs = parse_freqs(freq_hz)
        try:
            p = model.axis_params(axis, p_bar)  # type: ignore[arg-type]
        except ValueError as exc:
            raise UserError(str(exc)) from None
        jj = model.inertia(mass)
        w = 2 * np.pi * np.array(freqs)
        mag = np.abs(model.frf(axis, freqs, p_bar, mass))  # type: ignore[arg-type]
        # Continuous phase of η/((Ts+1)(Js²+ds+k)) with η, T, d, k > 0: in (-270°, 0°].
        phase = -np.degrees(np.arctan(w * p.T) + np.arctan2(p.d * w, p.k - jj * w**2))
        if as_json:
            typer.echo(
                json.dumps({"freq_hz": freqs, "mag": mag.tolist(), "phase_deg": phase.tolist()})
            )
        else:
            typer.echo(
                f"G_{axis}(p̄={p_bar:g} bar, m={mass:g} kg): freq [Hz], |G| [rad/bar], phase [deg]"
            )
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
            raise UserError(
                f"--freq-hz: {part.strip()!r} is not a number (expected e.g. --freq-hz 0.5,1,2)"
            ) from None
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"--freq-hz: every frequency must be finite and > 0 Hz, got {v}")
        out.append(v)
    return out
