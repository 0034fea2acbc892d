"""Shared pieces of the command line: common options, error handling, run set-up.

Every experiment command takes ``--out DIR``, ``--seed``, ``--config FILE`` (YAML or TOML) and
``--set key=value`` (dotted overrides).

Run directories: :mod:`softarm.cli_run`. Exit codes, recorded stops: :mod:`softarm.cli_guard`.

Commands declare only their own options and take the common ones as one
:class:`RunOptions`, added to their signature by :func:`experiment`.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from softarm.cli_guard import guarded
from softarm.cli_run import (
    RunOptions,
    echo_metrics,
    finish_run,
    open_cell,
    setup_run,
)
from softarm.pipeline.errors import RunFailedError, UserError

__all__ = [
    "RunFailedError", "RunOptions", "UserError", "echo_metrics", "finish_run", "guarded",
    "open_cell", "setup_run",
]  # fmt: skip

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

BackendOpt = Annotated[
    str,
    typer.Option(
        "--backend",
        help="The arm: sim (the twin), fake, net (a board on the link, docs/protocol.md), an "
        "entry point of softarm.backends, "
        "module.path:Name or path/to/file.py:Name (see docs/backends.md).",
    ),
]
BackendOptionOpt = Annotated[
    list[str] | None,
    typer.Option("--backend-option", help="key=value passed to the backend (repeatable)."),
]


McapOpt = Annotated[
    bool, typer.Option("--mcap", help="Also write each signals file as MCAP (Foxglove).")
]
ResumeOpt = Annotated[bool, typer.Option("--resume", help="Continue the run in --out.")]
_COMMON = {
    "out": OutOpt, "force": ForceOpt, "seed": SeedOpt, "config": ConfigOpt, "set_": SetOpt,
    "mcap": McapOpt,
}  # fmt: skip
_BACKEND = {"backend": BackendOpt, "backend_option": BackendOptionOpt}
_RESUME = {"resume": ResumeOpt, "allow_changed_config": AllowChangedConfigOpt}
_DEFAULTS = {"force": False, "seed": 0, "config": None, "set_": None, "mcap": False,
             "backend": "sim",
             "backend_option": None, "resume": False, "allow_changed_config": False}  # fmt: skip


def experiment(
    default_out: str, *, backend: bool = True, resume: bool = False
) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Give a command ``fn(run: RunOptions, **own)`` the common options; run it
    :func:`~softarm.cli_guard.guarded` (one-line errors, exit codes, stops recorded).

    The options ``--out`` (default ``default_out``), ``--force``, ``--seed``, ``--config``,
    ``--set``, ``--mcap``, with ``backend`` also ``--backend``/``--backend-option``, with
    ``resume`` also ``--resume``/``--allow-changed-config``, are appended to ``fn``'s own options
    and handed to it as one :class:`RunOptions`.
    """
    extra = {**_COMMON, **(_BACKEND if backend else {}), **(_RESUME if resume else {})}

    def deco(fn: Callable[..., None]) -> Callable[..., None]:
        own = [
            p for p in inspect.signature(fn, eval_str=True).parameters.values() if p.name != "run"
        ]
        added = [
            inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, annotation=ann,
                              default=Path(default_out) if name == "out" else _DEFAULTS[name])
            for name, ann in extra.items()
        ]  # fmt: skip

        @functools.wraps(fn)
        def wrapper(**kwargs: Any) -> None:
            run = RunOptions(**{k: kwargs.pop(k) for k in extra})
            guarded(lambda: fn(run, **kwargs))

        params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own] + added
        wrapper.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
        wrapper.__annotations__ = {p.name: p.annotation for p in params}
        return wrapper

    return deco
