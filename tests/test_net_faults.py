"""Link faults as rows of the fault matrix: each ends in its documented reaction within its stated
bound, with the peak chamber pressure never above the limit plus margin (SAFETY.md, R6).

Each row (:data:`softarm.experiments.link_rows.LINK_TABLE`) is a real-time hold run over
loopback against a virtual board serving in a thread (both loops at SCHED_FIFO where permitted,
as ``softarm faults`` runs them). The bounds come from the configured time-outs; times are
compared on the stack's clock (both clocks restart at the reset, within the transit time).
"""

from __future__ import annotations

import numpy as np
import pytest

from softarm.experiments.fault_matrix import Observed, Readout, run_row
from softarm.experiments.link_rows import LINK_TABLE, stops
from softarm.sim.fault_matrix import SimFaultCell
from softarm.simconfig import load_config
from softarm.supervisor import Supervisor, SupervisorConfig

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime


@pytest.mark.parametrize("spec", LINK_TABLE, ids=[r.name for r in LINK_TABLE])
def test_link_fault_row_ends_in_its_reaction(spec) -> None:  # type: ignore[no-untyped-def]
    cfg = load_config()
    row = run_row(spec, SimFaultCell(cfg), cfg.stack())
    limit = cfg.safety.max_pressure_bar + cfg.safety.trip_margin_bar
    assert row.handled, row.observed
    assert 0.5 < row.max_pressure_bar <= limit  # the hold was pressurised, and stayed in bounds
    if spec.reaction is None:  # keeps running: nothing to time
        assert row.time_to_reaction_s is None and "state running" in row.observed
    else:
        assert row.time_bound_s is not None and row.time_to_reaction_s is not None
        assert 0.0 <= row.time_to_reaction_s <= row.time_bound_s
        # the reaction is not early either: no stop before the time-out it waits for
        assert row.time_to_reaction_s >= 0.5 * (row.time_bound_s - 2 * cfg.timing.outer_dt_s)


def test_stop_check_fails_without_a_stop() -> None:
    """The stop rows' check is not vacuous: a run that never stopped fails it."""
    cfg = load_config().stack()
    sup = Supervisor(SupervisorConfig(max_pressure_bar=cfg.safety.max_pressure_bar))
    readout = Readout(1.2, np.zeros(3), 0)
    ok, text = stops(True, lambda o: 0.14)(Observed(cfg, sup, None, "", readout))
    assert not ok and "no stop" in text
