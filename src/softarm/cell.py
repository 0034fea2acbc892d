"""The simulated pick-and-place cell: the twin's scene moved to the task, and one cycle trial
of the stack on it (used by :class:`softarm.backends.twin_cell.TwinCell` and the fault matrix).

Simulation-side glue. The stack's trial is built from the plain
:class:`~softarm.config.StackConfig` (:meth:`SimConfig.stack`) and decides validity and the
learning mask from its measurements only; the twin's ground truth enters only as the score
(:class:`softarm.tasks.pick_and_place.Score`, source :data:`TWIN_SCORE`), recorded, never read
by the stack.
"""

from __future__ import annotations

from typing import Any

from softarm.simconfig import SimConfig

TWIN_SCORE = "twin judgement (the simulator's verdict from its ground truth)"


def cell_config(cfg: SimConfig) -> SimConfig:
    """The config with the twin's scene moved to the task's pick/place locations and mass."""
    from softarm.tasks.cycle import object_mass_kg

    pp = cfg.pick_and_place
    scene = cfg.twin.scene.model_copy(
        update={
            "pick_alpha_deg": pp.pick_alpha_deg,
            "pick_beta_deg": pp.pick_beta_deg,
            "place_alpha_deg": pp.place_alpha_deg,
            "place_beta_deg": pp.place_beta_deg,
            "object_mass_kg": object_mass_kg(cfg.stack()),
        }
    )
    return cfg.model_copy(update={"twin": cfg.twin.model_copy(update={"scene": scene})})


class SimCell:
    """The simulated cell of one pick-and-place cycle: a :class:`TwinCell` backend with the
    object on the tray and the stack's cycle trial on it (:attr:`trial`, scored by the twin).

    The trial is the pipeline's (:func:`softarm.pipeline.cycle_trial.cycle_trial`), built from the
    plain stack config; :attr:`backend` is its twin, for the fault matrix's ground-truth checks.
    """

    def __init__(self, cfg: SimConfig, seed: int, lpv: Any, cycle: Any) -> None:
        from softarm.backends.twin_cell import TwinCell
        from softarm.pipeline.cycle_trial import cycle_trial

        self.cell = TwinCell(cfg, seed)
        self.trial = cycle_trial(cfg.stack(), self.cell, lpv, cycle)
        self.backend = self.trial.tracking.backend
        self.fb = self.trial.tracking.fb
