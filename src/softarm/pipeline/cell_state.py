"""The slow state of a cell's arm kept beside a resumable run, so resuming is exact.

An arm carries state from one trial to the next (the silicone's creep). A cell that can
``snapshot(backend)`` and ``restore(backend, state)`` (the twin can; a real arm cannot) has
that state saved after every completed trial; a resumed run restores it before its first trial,
so it continues bit for bit like an uninterrupted run with the same seed. The file records how
many trials were done when it was taken and is used only if that matches the run's own count.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


class CellState:
    """Snapshots of ``backend`` of ``cell`` in ``path`` (JSON, written atomically)."""

    def __init__(self, cell: Any, backend: Any, path: Path) -> None:
        self.cell, self.backend, self.path = cell, backend, path
        self.enabled = hasattr(cell, "snapshot") and hasattr(cell, "restore")

    def save(self, done: int) -> None:
        """Record the state after ``done`` completed trials."""
        if self.enabled:
            from softarm.results import write_json

            write_json(self.path, {"done": done, "state": self.cell.snapshot(self.backend)})

    def restore(self, done: int) -> bool:
        """Restore the state saved after ``done`` trials; False if there is none to match."""
        if not self.enabled or done == 0 or not self.path.is_file():
            return False
        from softarm.ilc.storage import read_json

        data = read_json(self.path)
        if data.get("done") != done:
            return False
        self.cell.restore(self.backend, data["state"])
        return True
