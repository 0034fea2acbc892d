"""The simulated side of the fault matrix: arms with a row's ``twin.faults`` injected.

The table of faults and the function that runs it are control-side, in
:mod:`softarm.experiments.fault_matrix`. This module builds the simulated arms for it
(:class:`SimFaultCell`): it writes a row's fault spec into the twin's config, runs the task rows
in the simulated pick-and-place cell, and reads the simulated valve board afterwards.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from softarm.backends.base import Backend
from softarm.backends.net import NetBackend, NetCell
from softarm.experiments.fault_matrix import Readout, Row, TaskRun, run_table, summarise
from softarm.experiments.link_rows import FULL_TABLE
from softarm.runner import sim_observer
from softarm.sim.backend import SimBackend
from softarm.sim.linkfaults import LinkFaults
from softarm.sim.served import Served, served_board
from softarm.simconfig import SimConfig
from softarm.twin.faults import FaultSpec

__all__ = ["Row", "SimFaultCell", "run_matrix", "summarise", "with_faults"]


def with_faults(cfg: SimConfig, faults: str) -> SimConfig:
    """``cfg`` with ``twin.faults`` replaced by the YAML list ``faults`` (validated)."""
    specs = tuple(FaultSpec.model_validate(f) for f in (yaml.safe_load(faults) or []))
    return cfg.model_copy(update={"twin": cfg.twin.model_copy(update={"faults": specs})})


@dataclass
class SimLinkArm:
    """A virtual valve board serving in a thread and the stack's backend on the link to it."""

    served: Served
    backend: NetBackend

    def readout(self) -> Readout:
        """The board's peak and final true chamber pressures, its first heartbeat vent, the
        link faults it injected and the datagrams either end dropped or ignored."""
        board = self.served.board
        arm = board.arm
        now = np.zeros(3) if arm is None else np.array(arm.truth.p_bar, dtype=float)
        counts = {**board.shaper.injected, **self.backend.counter.counts}
        vents = board.stats.vent_after_s
        return Readout(
            board.stats.peak_pressure_bar,
            now,
            0 if arm is None else arm.rejected_pressure_samples,
            vents[0] if vents else None,
            counts,
        )


class SimFaultCell:
    """:class:`~softarm.experiments.fault_matrix.FaultCell` on the twin.

    Parameters
    ----------
    cfg : SimConfig
        The configuration whose ``twin`` section the arms are built from (the rows' faults
        replace ``twin.faults``).
    """

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg

    def backend(
        self, twin_faults: str, seed: int
    ) -> tuple[Backend, Callable[[], dict[str, float]] | None]:
        """A :class:`SimBackend` with ``twin_faults`` injected and its ground-truth observer."""
        sim = SimBackend(with_faults(self.cfg, twin_faults), seed=seed)
        return sim, sim_observer(sim)

    def readout(self, backend: Backend) -> Readout:
        """Peak and final true chamber pressures, and the samples the valve board rejected."""
        assert isinstance(backend, SimBackend)
        return Readout(
            backend.max_pressure_bar,
            np.array(backend.truth.p_bar, dtype=float),
            backend.rejected_pressure_samples,
        )

    def task_trial(self, twin_faults: str, seed: int, model: Any, cycle: Any) -> TaskRun:
        """One cycle (trial 0, zero correction) in the simulated pick-and-place cell."""
        from softarm.model.params import AXES
        from softarm.sim.cell import SimCell

        cell = SimCell(with_faults(self.cfg, twin_faults), seed, model, cycle)
        zero = {str(a): np.zeros(cycle.trajectory.n_samples) for a in AXES}
        _, rec = cell.trial.run(zero, 0)
        log = cell.trial.last_log
        assert log is not None
        return TaskRun(log, rec, self.readout(cell.backend))

    @contextmanager
    def link_arm(
        self, twin_faults: str, link_faults: Sequence[str], seed: int, rt_priority: int
    ) -> Iterator[SimLinkArm]:
        """A :class:`~softarm.sim.board.VirtualBoard` with ``twin_faults`` and ``link_faults``
        serving on a free loopback port for the block, both loops at ``rt_priority``."""
        cfg = with_faults(self.cfg, twin_faults)
        net = cfg.net.model_copy(update={"rt_priority": rt_priority})
        cfg = cfg.model_copy(update={"net": net})
        with served_board(cfg, seed, LinkFaults.parse(list(link_faults))) as served:
            backend = NetCell.from_config(served.cfg).backend()
            try:
                yield SimLinkArm(served, backend)
            finally:
                backend.close()


def run_matrix(
    cfg: SimConfig,
    seed: int = 0,
    on_row: Callable[[Row], None] | None = None,
    model: Any = None,
) -> list[Row]:
    """Run the whole fault matrix on the twin, then the link rows over loopback to a virtual
    valve board (:data:`softarm.experiments.link_rows.LINK_TABLE`); returns the rows
    (``handled``: it passed).

    With an identified ``model`` the task rows (heavier object, missed pick) run a
    pick-and-place cycle with the controller; without one they are left out.
    """
    cell = SimFaultCell(cfg)
    return run_table(cell, cfg.stack(), model=model, seed=seed, table=FULL_TABLE, on_row=on_row)
