"""How a command ends: one clear line and an exit code, and the stop recorded in its run.

Exit codes: 0 success, 2 bad input (config, option value, data file, run directory, corrupt
run file), 3 the run failed (unsafe command, backend fault), 130 interrupted (Ctrl-C), 143
terminated (SIGTERM, handled like Ctrl-C: the arm is vented). Each stop is recorded in the open
run's manifest as ``stopped`` with its cause (``interrupted``, ``terminated``, ``error: …``).
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any, TypeVar

import typer

from softarm.config import ConfigError
from softarm.pipeline.errors import RunFailedError, UserError
from softarm.store import RunDirError, StorageError, Terminated, open_stores, stop_cause

T = TypeVar("T")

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
    (its lock released) when ``fn`` ends. Before that, every cell ``fn`` opened is closed (its
    backends vented and released, :func:`softarm.backends.lifecycle.close_cells`), on every
    exit path, and its summary line is printed.
    """
    from softarm.backends.lifecycle import close_cells, open_cells
    from softarm.backends.net import LinkError
    from softarm.runner import UnsafeCommandError

    before = {id(st) for st in open_stores()}
    cells_before = {id(c) for c in open_cells()}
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
    except (RunFailedError, UnsafeCommandError, LinkError) as exc:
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
        for line in close_cells(cells_before):
            typer.echo(line, err=True)
        for st in reversed(open_stores()):
            if id(st) not in before:
                st.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    raise AssertionError("unreachable")  # pragma: no cover
