"""Shared pieces of the command line: common options, error handling, run set-up.

Every experiment command takes ``--out DIR``, ``--seed``, ``--config FILE`` (YAML or TOML) and
``--set key=value`` (dotted overrides).

Run directories (see :mod:`softarm.store`):

* ``--out`` is refused when it is empty, ``/``, the home directory, the current directory or
  one of its parents, under a regular file, not writable, a non-empty directory that is not a
  softarm run, or a run held by another softarm process (the holder is named).
* An existing softarm run is refused unless ``--force`` (replace it) or ``--resume`` (continue
  it) is given. ``--force`` deletes only the files softarm wrote (listed in the run's ledger)
  and the directories it made that are then empty; any other file is kept and named.
* A run whose last session *failed* (its manifest ends with ``stopped`` and an ``error:``
  cause: bad input found late, a refused or failed run) is replaced by a plain rerun without
  ``--force``, so that the corrected command just works. A run stopped by Ctrl-C, SIGTERM or a
  kill is kept: it may be worth resuming, so replacing it needs ``--force``.
* ``--resume`` refuses changed settings (``--seed``, ``--set``, ``--config``) with the list of
  differing keys unless ``--allow-changed-config`` is given; then the new configuration is
  stored beside the old one and the change is recorded in the manifest.

Exit codes: 0 success, 2 bad input (config, option value, data file, run directory, corrupt
run file), 3 the run failed (unsafe command, backend fault), 130 interrupted (Ctrl-C), 143
terminated (SIGTERM, handled like Ctrl-C: the arm is vented). Each stop is recorded in the open
run's manifest as ``stopped`` with its cause (``interrupted``, ``terminated``, ``error: …``).
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from softarm.config import ConfigError, SoftarmConfig, config_to_dict, load_config
from softarm.results import append_manifest, provenance
from softarm.store import (
    RunDirError,
    RunStore,
    StorageError,
    Terminated,
    open_run,
    open_stores,
    stop_cause,
    store_of,
)

OutOpt = Annotated[Path, typer.Option("--out", help="Run directory to create.")]
ForceOpt = Annotated[
    bool,
    typer.Option("--force", help="Replace an existing run (only the files softarm wrote)."),
]
AllowChangedConfigOpt = Annotated[
    bool,
    typer.Option(
        "--allow-changed-config",
        help="With --resume: continue although --seed/--set/--config differ from the run's "
        "(the change is recorded in its manifest).",
    ),
]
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


_last_cause: list[str] = []  # the cause of the last failure, for enclosing guarded() calls


def _fail(msg: str, code: int, cause: str) -> None:
    _last_cause[:] = [cause]
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def _on_sigterm(signum: int, frame: Any) -> None:
    raise Terminated("terminated")


def _stop_opened(before: set[int], cause: str) -> None:
    """Record ``stopped`` in every run opened since ``before`` and not completed."""
    for st in open_stores():
        if id(st) not in before:
            st.stop(cause)


def guarded(fn: Callable[[], T]) -> T:
    """Run command body ``fn``, turning errors into one clear line and an exit code.

    SIGTERM raises :class:`softarm.store.Terminated` (a ``KeyboardInterrupt``), so it ends a run
    through the same stop sequence as Ctrl-C (the runner vents on any exception). Every run
    opened by ``fn`` and not completed gets a ``stopped`` record with the cause, and is closed
    (its lock released) when ``fn`` ends.
    """
    from softarm.runner import UnsafeCommandError

    before = {id(st) for st in open_stores()}
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (e.g. inside a test runner thread)
        pass
    try:
        return fn()
    except (ConfigError, RunDirError, UserError, StorageError) as exc:
        _stop_opened(before, stop_cause(exc))
        _fail(str(exc), 2, stop_cause(exc))
    except (RunFailedError, UnsafeCommandError) as exc:
        _stop_opened(before, stop_cause(exc))
        _fail(str(exc), 3, stop_cause(exc))
    except KeyboardInterrupt as exc:
        cause = stop_cause(exc)
        _stop_opened(before, cause)
        _fail(cause, 143 if cause == "terminated" else 130, cause)
    except typer.Exit as exc:  # a nested command failed and already said why
        if exc.exit_code:
            _stop_opened(before, _last_cause[0] if _last_cause else f"error: exit {exc.exit_code}")
        raise
    except Exception as exc:  # a bug: recorded, then the traceback
        _stop_opened(before, f"error: {type(exc).__name__}: {exc}")
        raise
    finally:
        for st in reversed(open_stores()):
            if id(st) not in before:
                st.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    raise AssertionError("unreachable")  # pragma: no cover


def setup_run(
    out: Path,
    force: bool,
    seed: int,
    config: Path | None,
    overrides: list[str] | None,
    resume: bool = False,
    allow_changed_config: bool = False,
) -> tuple[SoftarmConfig, Path]:
    """Validate the config, then open the run (see :func:`softarm.store.open_run`).

    A fresh run gets its marker, ``config.yaml``, ``provenance.json`` and a ``started`` line; a
    resumed one (``resume``) is compared with the stored settings (refused if they differ,
    unless ``allow_changed_config``) and gets a ``resumed`` line. Call it after every other
    input of the command was validated: ``force`` deletes at this point. The run stays locked
    until the command's :func:`guarded` ends. Returns the config and the run directory.
    """
    cfg = load_config(config, overrides or [])
    store = open_run(
        out, force=force, resume=resume, allow_changed_config=allow_changed_config,
        config=config_to_dict(cfg), seed=seed, provenance=provenance(seed, sys.argv),
    )  # fmt: skip
    if store.kept:
        more = f" and {len(store.kept) - 3} more" if len(store.kept) > 3 else ""
        typer.echo(
            f"kept {len(store.kept)} file(s) softarm did not write in {store.dir}: "
            + ", ".join(store.kept[:3]) + more,
            err=True,
        )  # fmt: skip
    return cfg, store.dir


def open_command_run(*args: Any, **kwargs: Any) -> tuple[SoftarmConfig, RunStore]:
    """:func:`setup_run` (same arguments), returning the open :class:`RunStore`."""
    cfg, run_dir = setup_run(*args, **kwargs)
    store = store_of(run_dir)
    assert store is not None and store.dir == run_dir
    return cfg, store


def finish_run(run_dir: Path, **info: Any) -> None:
    """Record in the run's manifest that the command completed."""
    st = store_of(run_dir)
    if st is not None and st.dir == Path(run_dir).resolve():
        st.complete(**info)
    else:
        append_manifest(Path(run_dir) / "manifest.jsonl", {"event": "completed", **info})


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
