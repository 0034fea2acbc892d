"""The built-in simulated arm as a pipeline cell (simulation side), and its pick-and-place scene.

:class:`TwinCell` builds :class:`~softarm.sim.backend.SimBackend` s from the simulation config
(the twin's true parameters live only there), logs the twin's ground truth into the separate
``truth/`` channels and gives the twin's physical verdict on a pick-and-place trial as the
experiment's *score*. The stack (:mod:`softarm.pipeline`) never reads either to decide anything.

:func:`cell_config` moves the twin's scene (tray, box, object) to the task's locations;
:class:`SimCell` is one cycle trial of the stack on the twin, for the fault matrix.

The scene is built for the upright arm (the paper's Fig. 1: tray and box below the tip, the
object held up by the seal against gravity along −e_x). A twin with another
``twin.mechanics.orientation`` can be identified, tracked and taught, but its pick-and-place is
refused (:func:`check_scene`) rather than judged in a scene that does not fit it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numpy.typing import NDArray

from softarm.backends.base import Backend, Measurement
from softarm.sim.backend import SimBackend
from softarm.simconfig import SimConfig


class TwinCell:
    """Simulated cell: the twin, its tray and box, seeded by ``seed``.

    Parameters
    ----------
    cfg : SimConfig
        The simulation config (``twin.*`` plus the stack's timing and pressure loops).
    seed : int
        Seed of the twin's noise and per-trial disturbances.
    """

    kind = "twin"

    def __init__(self, cfg: SimConfig, seed: int = 0) -> None:
        self.cfg = cfg
        self.seed = seed

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> SimBackend:
        """A fresh twin with ``load_kg`` mounted or the object on the tray."""
        if with_object:
            b = SimBackend(cell_config(self.cfg), seed=self.seed)
            b.place_object(True)
        else:
            b = SimBackend(self.cfg, seed=self.seed)
        if load_kg:
            b.mount_load(load_kg)
        return b

    def reset(
        self, backend: Backend, setpoints_bar: NDArray[Any], settle_s: float, trial: int
    ) -> Measurement:
        """Trial ``trial``: its own disturbances, viscoelastic state carried over."""
        assert isinstance(backend, SimBackend)
        return backend.reset(setpoints_bar, settle_s, trial=trial, keep_state=True)

    def observer(self, backend: Backend) -> Callable[[], dict[str, float]] | None:
        """The twin's ground truth for the ``truth/`` channels."""
        from softarm.runner import sim_observer

        return sim_observer(backend)

    def check_task(self, task: str) -> None:
        """Refuse ``task`` when the twin cannot stage it (pick_and_place: :func:`check_scene`)."""
        if task == "pick_and_place":
            check_scene(self.cfg)

    def score(self, backend: Backend) -> Any | None:
        """The twin's physical verdict on the last cycle (seal, tray, landing): a score."""
        from softarm.tasks.pick_and_place import Score
        from softarm.twin.scene import judge

        assert isinstance(backend, SimBackend)
        o = judge(backend.d, cell_config(self.cfg).twin, backend.sealed_once)
        return Score(o.success, o.cause, o.landing_offset_m, TWIN_SCORE, object_truth(backend))

    def snapshot(self, backend: Backend) -> dict[str, Any]:
        """The twin's state between trials (what :meth:`reset` carries over), as plain data.

        Restored by :meth:`restore` in a new process, the next trial runs bit for bit as it
        would have without the interruption (a resumed run equals an uninterrupted one).
        """
        assert isinstance(backend, SimBackend)
        return {
            "x": backend.x.tolist(),
            "d": backend.d.tolist(),
            "ring": backend.ring.tolist(),
            "tick": backend.tick,
            "started": backend._started,
        }

    def restore(self, backend: Backend, state: dict[str, Any]) -> None:
        """Put the twin back into a state taken by :meth:`snapshot`."""
        import numpy as np

        assert isinstance(backend, SimBackend)
        backend.x[:] = np.asarray(state["x"], dtype=float)
        backend.d[:] = np.asarray(state["d"], dtype=float)
        ring = np.asarray(state["ring"], dtype=float)
        backend.ring[:] = np.nan  # a state saved before the ring held the radius: R unknown
        backend.ring[:, : ring.shape[1]] = ring
        backend.tick = int(state["tick"])
        backend._started = bool(state["started"])


def object_truth(backend: SimBackend) -> dict[str, Any]:
    """The trial's true object (twin ground truth, for the score only): mass [kg] and name."""
    from softarm.twin import pidx as P

    d = backend.disturbance
    return {"object_mass_kg": float(backend.p[P.OBJ_MASS]), "object_name": d.object_name}


TWIN_SCORE = "twin judgement (the simulator's verdict from its ground truth)"


def check_scene(cfg: SimConfig) -> None:
    """Refuse a pick-and-place scene on a twin that is not upright.

    Raises
    ------
    UserError
        ``twin.mechanics.orientation`` is not ``upright`` (exit code 2 on the command line).
    """
    from softarm.arm_spec import gravity_direction
    from softarm.pipeline.errors import UserError

    o = cfg.twin.mechanics.orientation
    if gravity_direction(o) != gravity_direction("upright"):
        raise UserError(
            f"twin.mechanics.orientation={o!r}: the twin's pick-and-place scene (tray, box, "
            "object on the seal) is built for the upright arm only; allowed: upright. "
            "identify, track and learn run on any orientation"
        )


def cell_config(cfg: SimConfig) -> SimConfig:
    """The config with the twin's scene moved to the task's pick/place locations (refused for
    a twin that is not upright: :func:`check_scene`).

    The object (its mass or its per-trial distribution) stays the twin's own
    (``twin.scene.object_mass_kg``, ``object_mass_range_kg``, ``object_types``): what the
    controller is told (``pick_and_place.object_mass_kg`` or ``object_mass_prior_kg``) is a
    belief and never changes the truth.
    """
    check_scene(cfg)

    pp = cfg.pick_and_place
    scene = cfg.twin.scene.model_copy(
        update={
            "pick_alpha_deg": pp.pick_alpha_deg,
            "pick_beta_deg": pp.pick_beta_deg,
            "place_alpha_deg": pp.place_alpha_deg,
            "place_beta_deg": pp.place_beta_deg,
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
        from softarm.pipeline.cycle_trial import cycle_trial

        self.cell = TwinCell(cfg, seed)
        self.trial = cycle_trial(cfg.stack(), self.cell, lpv, cycle)
        self.backend = self.trial.tracking.backend
        self.fb = self.trial.tracking.fb
