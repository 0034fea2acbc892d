"""The paper's pipeline as a typed Python API: one function per step, on any cell.

Each step takes the configuration, a :class:`~softarm.pipeline.cell.Cell` (the built-in twin,
:class:`softarm.backends.fake.FakeCell`, or your arm) and the artefacts it needs, and returns a
:class:`~softarm.pipeline.cell.StepResult` (metrics, signals, figures, files, and its main
artefact as ``value``), which :func:`save_result` writes into a run directory. The command line
(:mod:`softarm.cli`) only parses, calls these and prints.

========================  =============================================================
step                      function
========================  =============================================================
decoupling (Fig. 3)       :func:`decouple`
identification (Sec. IV)  :func:`identify` → ``value``: the :class:`~softarm.model.LPVModel`
tracking (Fig. 7)         :func:`track`
learning a phase (Sec. V) :func:`learn_phase` → ``value``: the correction [rad]
pick-and-place (Sec. VI)  :func:`pick_and_place` (all stages, joint learning, trials)
trials                    :func:`run_trials`
========================  =============================================================
"""

from softarm.pipeline.cell import Cell, StepResult, save_result
from softarm.pipeline.decouple import decouple
from softarm.pipeline.errors import RunFailedError, UserError
from softarm.pipeline.identify import identify, load_model, model_or_identify
from softarm.pipeline.learn import learn_phase
from softarm.pipeline.pick_and_place import (
    build_cycle,
    pick_and_place,
    resampled_correction,
    run_trials,
)
from softarm.pipeline.track import track

__all__ = [
    "Cell",
    "RunFailedError",
    "StepResult",
    "UserError",
    "build_cycle",
    "decouple",
    "identify",
    "learn_phase",
    "load_model",
    "model_or_identify",
    "pick_and_place",
    "resampled_correction",
    "run_trials",
    "save_result",
    "track",
]
