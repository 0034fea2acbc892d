"""The twin in simulated time with the link's step-timing artefact, as a backend plug-in (the
in-process reproduction of issue #15's link excess).

The twin runs in chunks of one capture period (5 ticks = 5 ms), as the sim-server's board does
(:func:`softarm.sim.board.board_config`). Per 20 ms step of the stack, drawn independently with a
generator seeded by ``[seed, trial, 99]``:

* with probability ``p_stale`` the stack reads the measurement of the chunk before the newest
  one (5 ms old), as over the link when the step's release races the board's chunk;
* with probability ``p_late`` the step's command reaches the board one chunk late (its first
  5 ms run on the previous command).

Either way a random 5 ms of loop delay on a share of the steps. As on the board, only the last
chunk of a step draws a fresh pressure sample (:meth:`softarm.sim.backend.SimBackend.step`,
``fresh_sample``), so the twin's noise realisation is the plain twin's: with both 0 the signals
equal the plain twin's bit for bit. Run it as::

    softarm pick-and-place --backend benchmarks/link_timing_cell.py:LinkTimingCell \\
        --backend-option p_stale=0.5 --model RUN/identify/model.json --warm-start-from RUN \\
        --iterations 3 --trials 20 --set pick_and_place.iteration0_trials=0 --out OUT
"""

from __future__ import annotations

from typing import Any

import numpy as np

from softarm.backends.base import Command, Measurement
from softarm.sim.board import board_config
from softarm.sim.cell import TwinCell
from softarm.timing import Clock


class Chunked:
    """A twin stepped in capture-period chunks behind the stack's 50 Hz step (see the module)."""

    def __init__(self, inner: Any, clock: Clock, p_stale: float, p_late: float, seed: int):
        self.inner, self.clock = inner, clock
        self.p_stale, self.p_late, self.seed = p_stale, p_late, seed
        self.prev = Command(np.zeros(3))
        self.rng = np.random.default_rng([seed, 0, 99])

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reset(
        self, setpoints_bar: Any, settle_s: float = 2.0, *, trial: int | None = None,
        keep_state: bool = False,
    ) -> Measurement:  # fmt: skip
        """The twin's reset; the held command is the rest setpoints."""
        m: Measurement = self.inner.reset(
            setpoints_bar, settle_s, trial=trial, keep_state=keep_state
        )
        self.prev = Command(np.asarray(setpoints_bar, dtype=float))
        self.rng = np.random.default_rng([self.seed, self.inner.trial, 99])
        return m

    def step(self, command: Command) -> Measurement:
        """One 20 ms step as chunks, with the drawn late command and stale measurement."""
        late = self.rng.random() < self.p_late
        stale = self.rng.random() < self.p_stale
        chunks = self.clock.ratio // self.inner.clock.ratio
        out = [
            self.inner.step(self.prev if k == 0 and late else command, fresh_sample=k == chunks - 1)
            for k in range(chunks)
        ]
        self.prev = command
        return out[-2] if stale else out[-1]


class LinkTimingCell(TwinCell):
    """:class:`TwinCell` whose backends are :class:`Chunked` (options ``p_stale``, ``p_late``,
    each in [0, 1])."""

    def __init__(self, cfg: Any, seed: int = 0, p_stale: float = 0.0, p_late: float = 0.0):
        super().__init__(cfg, seed)
        for name, p in (("p_stale", p_stale), ("p_late", p_late)):
            if not 0.0 <= float(p) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {p}")
        self.p_stale, self.p_late = float(p_stale), float(p_late)

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> Any:
        """A chunked twin with ``load_kg`` mounted or the object on the tray."""
        clock = Clock(self.cfg.timing.inner_rate_hz, self.cfg.timing.outer_rate_hz)
        inner = TwinCell(board_config(self.cfg), self.seed).backend(load_kg, with_object)
        return Chunked(inner, clock, self.p_stale, self.p_late, self.seed)

    def reset(self, backend: Any, setpoints_bar: Any, settle_s: float, trial: int) -> Measurement:
        """Trial ``trial``, the slow state carried over (as :class:`TwinCell`)."""
        return backend.reset(setpoints_bar, settle_s, trial=trial, keep_state=True)  # type: ignore[no-any-return]

    def observer(self, backend: Any) -> Any:
        """The twin's ground truth of the inner twin."""
        return super().observer(backend.inner)

    def score(self, backend: Any) -> Any:
        """The twin's verdict on the inner twin."""
        return super().score(backend.inner)

    def snapshot(self, backend: Any) -> dict[str, Any]:
        """The inner twin's state between trials."""
        return super().snapshot(backend.inner)

    def restore(self, backend: Any, state: dict[str, Any]) -> None:
        """Put the inner twin back into ``state``."""
        super().restore(backend.inner, state)
