"""Stage bookkeeping of a multi-step run: a stage done in an earlier session is skipped.

Each completed stage appends ``{"event": "stage_done", "stage": name, "seconds": s}`` to the run's
``manifest.jsonl``. Stages that grow with their arguments (trials, joint iterations) are not
marked done: they resume at the level of their own records instead.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")


class Stages:
    """The stages of the run in ``run_dir`` (read once from its manifest)."""

    def __init__(self, run_dir: Path, echo: Callable[[str], None] = print) -> None:
        from softarm.results import read_manifest

        self.dir = run_dir
        self.manifest = run_dir / "manifest.jsonl"
        self.echo = echo
        self.done = {
            r["stage"]: r for r in read_manifest(self.manifest) if r.get("event") == "stage_done"
        }
        self.seconds: dict[str, float] = {k: float(v["seconds"]) for k, v in self.done.items()}

    def run(self, name: str, fn: Callable[[], T], mark: bool = True) -> T | None:
        """Run stage ``name`` unless done before (then None); ``mark``: record it as done."""
        from softarm.results import append_manifest

        if name in self.done:
            self.echo(f"{name} done before, skipped")
            return None
        self.echo(f"{name} …")
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        self.seconds[name] = self.seconds.get(name, 0.0) + dt
        if mark:
            rec = {"event": "stage_done", "stage": name, "seconds": self.seconds[name]}
            append_manifest(self.manifest, rec)
            self.done[name] = rec
        return out


Progress = Callable[[int, int], None]
ProgressFactory = Callable[[str, int], AbstractContextManager[Progress]]


def no_progress(label: str, total: int) -> AbstractContextManager[Progress]:
    """A progress bar that shows nothing (``with no_progress(...) as bar: bar(done, total)``)."""
    return nullcontext(lambda done, total_: None)
