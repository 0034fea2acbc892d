"""Progress bars on stderr for long steps: ``with bar(label, total) as b: b(done, total)``."""

from __future__ import annotations

import sys
from types import TracebackType

import typer


class bar:
    """Progress bar on stderr whose ``__call__(done, total)`` moves it to ``done``."""

    def __init__(self, label: str, total: int) -> None:
        self._cm = typer.progressbar(length=max(total, 1), label=label, file=sys.stderr)
        self._pos = 0

    def __enter__(self) -> bar:
        self._bar = self._cm.__enter__()
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._cm.__exit__(t, e, tb)

    def __call__(self, done: int, total: int) -> None:
        if done > self._pos:
            self._bar.update(done - self._pos)
            self._pos = done
