"""The end of a cell: what a command opened is closed on every exit path.

A command opens its cell with :func:`softarm.cli_run.open_cell`, which registers it here
(:func:`opened`). :func:`softarm.cli_guard.guarded`, around every command, calls
:func:`close_cells` when the command ends, whatever the way: a normal end, a protective stop, a
failed run, an error, Ctrl-C or SIGTERM. Closing a cell (its optional ``close()``) closes every
backend it handed out (vent and release: link sessions, the serial line, the motion-capture
thread and client); a cell's optional ``summary()`` gives one line for the command's output
(e.g. the capture counts of ``--backend mocap``). A cell without ``close`` (the twin, the fake)
has nothing to release.
"""

from __future__ import annotations

import threading
from typing import Any, TypeVar

T = TypeVar("T")

_OPEN: list[Any] = []
_LOCK = threading.Lock()


def opened(cell: T) -> T:
    """Register ``cell`` as open (until :func:`close_cells`) and return it."""
    with _LOCK:
        _OPEN.append(cell)
    return cell


def open_cells() -> list[Any]:
    """The cells registered and not yet closed, oldest first."""
    with _LOCK:
        return list(_OPEN)


def close_cells(before: set[int] | None = None) -> list[str]:
    """Close the open cells not in ``before`` (ids), newest first, and unregister them.

    Returns one line per closed cell: its ``summary()`` if it has one, or why closing it failed
    (an exception while closing is reported, never raised, so it cannot hide the reason the
    command ended).
    """
    keep = before or set()
    with _LOCK:
        mine = [c for c in _OPEN if id(c) not in keep]
        _OPEN[:] = [c for c in _OPEN if id(c) in keep]
    lines = []
    for cell in reversed(mine):
        name = getattr(cell, "kind", type(cell).__name__)
        try:
            close = getattr(cell, "close", None)
            if close is not None:
                close()
            summary = getattr(cell, "summary", None)
            if summary is not None:
                lines.append(str(summary()))
        except Exception as exc:  # closing must not mask how the command ended
            lines.append(f"{name}: closing failed: {type(exc).__name__}: {exc}")
    return lines
