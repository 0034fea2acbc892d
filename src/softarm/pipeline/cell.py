"""What a pipeline step runs on: a *cell* (the arm and its surroundings) and a step's result.

A :class:`Cell` hands out backends (the boundary of :mod:`softarm.backends.base`: 50 Hz pressure
setpoints in, measurements out) and resets them between trials. The stack never sees more of
it: on the built-in simulated arm :class:`softarm.sim.cell.TwinCell` adds ground-truth
channels for the logs (:meth:`Cell.observer`) and the simulator's verdict on a pick-and-place
trial (:meth:`Cell.score`), which only ever reach metrics and reports, never a decision of the
stack. On hardware both return ``None``.

A step returns a :class:`StepResult`; :func:`save_result` writes it into a run directory.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from numpy.typing import NDArray

from softarm.backends.base import Backend, Measurement
from softarm.runner import RunLog

Observer = Callable[[], dict[str, float]]


class Cell(Protocol):
    """The arm a pipeline runs on (simulated, fake or real)."""

    kind: str  # "twin", "fake", "hardware", …

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> Backend:
        """A backend with ``load_kg`` [kg] fixed at the tip (tracking, learning of a phase) or,
        ``with_object``, the object waiting on the tray at the pick location (pick-and-place)."""
        ...

    def reset(
        self, backend: Backend, setpoints_bar: NDArray[Any], settle_s: float, trial: int
    ) -> Measurement:
        """Start trial number ``trial`` from rest at ``setpoints_bar`` [bar] after ``settle_s``
        [s]; the arm's slow (viscoelastic) state carries over from the previous trial."""
        ...

    def observer(self, backend: Backend) -> Observer | None:
        """Ground-truth channels for the logs (``truth/`` group), or None."""
        ...

    def score(self, backend: Backend) -> Any | None:
        """The cell's own verdict on the last pick-and-place trial (success, cause, landing
        offset), or None where nobody can judge (hardware). An experiment's score only."""
        ...


@dataclass
class StepResult:
    """What a step produced, in memory.

    Attributes
    ----------
    name : str
        Step name (``identify``, ``track``, …).
    metrics : dict
        Headline figures, saved as ``metrics.json``.
    signals : dict
        ``file stem -> (RunLog, attributes)``, saved as ``<stem>.h5``.
    figures : dict
        ``file stem -> matplotlib Figure``, saved as ``figures/<stem>.png``.
    files : dict
        ``file name -> writer(path)`` for other artefacts (``model.json``, ``data.csv`` …).
    value : Any
        The step's main artefact for the next step (the model, a correction, …).
    """

    name: str
    metrics: dict[str, Any]
    signals: dict[str, tuple[RunLog, dict[str, Any]]] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    files: dict[str, Callable[[Path], None]] = field(default_factory=dict)
    value: Any = None


def save_result(result: StepResult, run_dir: Path) -> None:
    """Write ``result`` into ``run_dir``: signals, figures, artefacts, then ``metrics.json``."""
    from softarm.plots import save_figure
    from softarm.results import save_signals, write_json

    for stem, (log, attrs) in result.signals.items():
        save_signals(run_dir / f"{stem}.h5", log, attrs)
    for stem, fig in result.figures.items():
        save_figure(fig, run_dir / "figures" / f"{stem}.png")
    for name, writer in result.files.items():
        writer(run_dir / name)
    write_json(run_dir / "metrics.json", result.metrics)
