"""Shared pieces of the command line: common options, error handling, run set-up.

Every experiment command takes ``--out DIR`` (refused if it exists, unless ``--force``),
``--seed``, ``--config FILE`` (YAML or TOML) and ``--set key=value`` (dotted overrides).
Exit codes: 0 success, 2 bad input (config, option value, data file, existing run directory),
3 the run failed (unsafe command, backend fault), 130 interrupted.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from softarm.config import ConfigError, SoftarmConfig, config_to_dict, load_config
from softarm.results import (
    RunDirError,
    append_manifest,
    prepare_run_dir,
    provenance,
    write_config,
    write_json,
)

OutOpt = Annotated[Path, typer.Option("--out", help="Run directory to create.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Overwrite an existing run directory.")]
SeedOpt = Annotated[
    int, typer.Option("--seed", min=0, help="Seed of the run (noise, disturbances).")
]
ConfigOpt = Annotated[
    Path | None, typer.Option("--config", help="Configuration file (YAML or TOML).")
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set", help="Override one config value, e.g. --set twin.effects.flex_mode=false"
    ),
]

T = TypeVar("T")


from softarm.pipeline.errors import RunFailedError, UserError  # noqa: E402

__all__ = ["RunFailedError", "UserError"]


def _fail(msg: str, code: int) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def _on_sigterm(signum: int, frame: Any) -> None:
    raise SystemExit(143)


def guarded(fn: Callable[[], T]) -> T:
    """Run ``fn`` turning user errors into one clear line and an exit code.

    SIGTERM is turned into ``SystemExit`` so that it ends a run through the same stop sequence
    as Ctrl-C and exceptions (the runner vents on any exception).
    """
    import signal

    from softarm.runner import UnsafeCommandError

    try:
        signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (e.g. inside a test runner thread)
        pass
    try:
        return fn()
    except (ConfigError, RunDirError, UserError) as exc:
        _fail(str(exc), 2)
    except (RunFailedError, UnsafeCommandError) as exc:
        _fail(str(exc), 3)
    except KeyboardInterrupt:
        _fail("interrupted", 130)
    raise AssertionError("unreachable")  # pragma: no cover


def setup_run(
    out: Path,
    force: bool,
    seed: int,
    config: Path | None,
    overrides: list[str] | None,
    resume: bool = False,
) -> tuple[SoftarmConfig, Path]:
    """Validate the config and create the run directory with config.yaml and provenance.json
    (``resume``: continue the run in ``out``)."""
    cfg = load_config(config, overrides or [])
    if resume:
        if not (out / "manifest.jsonl").is_file():
            raise UserError(f"--resume: {out} holds no softarm run")
        return cfg, prepare_run_dir(out, resume=True)
    run_dir = prepare_run_dir(out, force=force)
    write_config(run_dir / "config.yaml", config_to_dict(cfg))
    write_json(run_dir / "provenance.json", provenance(seed, sys.argv))
    append_manifest(run_dir / "manifest.jsonl", {"event": "started", "command": sys.argv[1:2]})
    return cfg, run_dir


def finish_run(run_dir: Path, **info: Any) -> None:
    """Record in the run's manifest that the command completed."""
    append_manifest(run_dir / "manifest.jsonl", {"event": "completed", **info})


def echo_metrics(metrics: dict[str, Any], keys: list[str]) -> None:
    """Print the headline metrics of a run."""
    for k in keys:
        if k in metrics:
            typer.echo(f"  {k}: {metrics[k]}")


BackendOpt = Annotated[
    str,
    typer.Option(
        "--backend",
        help="The arm: sim (the twin), fake, an entry point of softarm.backends, "
        "module.path:Name or path/to/file.py:Name (see docs/backends.md).",
    ),
]
BackendOptionOpt = Annotated[
    list[str] | None,
    typer.Option("--backend-option", help="key=value passed to the backend (repeatable)."),
]


def open_cell(backend: str, options: list[str] | None, cfg: Any, seed: int) -> Any:
    """The pipeline cell of ``--backend`` with its ``--backend-option`` values (YAML scalars)."""
    from softarm.backends.registry import BackendSpecError, make_cell
    from softarm.config import parse_overrides

    try:
        opts = parse_overrides(options or [])
    except ConfigError as exc:
        raise UserError(str(exc).replace("--set", "--backend-option")) from None
    try:
        return make_cell(backend, cfg, seed, opts)
    except BackendSpecError as exc:
        raise UserError(str(exc)) from None
