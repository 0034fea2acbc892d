"""Progress bars on stderr for long steps (rich; off when stderr is not a terminal).

Two ways to drive the same bar: :func:`bar` gives ``update(done, total)`` (the pipeline's
progress callbacks), :func:`progress_bar` gives ``advance(n)`` (the stepped-sine experiment).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

Advance = Callable[[int], None]
Update = Callable[[int, int], None]


@contextmanager
def bar(label: str, total: int, enabled: bool | None = None) -> Iterator[Update]:
    """A bar of ``total`` steps; the yielded ``update(done, total)`` moves it to ``done``."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    on = sys.stderr.isatty() if enabled is None else enabled
    cols = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"))
    with Progress(*cols, TimeElapsedColumn(), console=Console(stderr=True), disable=not on) as prog:
        task = prog.add_task(label, total=max(total, 1))

        def update(done: int, total_: int) -> None:
            prog.update(task, total=max(total_, done, 1), completed=done)

        yield update


@contextmanager
def progress_bar(total: int, description: str, enabled: bool | None = None) -> Iterator[Advance]:
    """The same bar, driven by increments: the yielded ``advance(n)`` adds ``n`` steps."""
    with bar(description, total, enabled) as update:
        done = [0]

        def advance(n: int) -> None:
            done[0] += n
            update(done[0], max(total, done[0]))

        yield advance
