"""The pick-and-place cycle as a trial of the learning driver, on any cell."""

from __future__ import annotations

from typing import Any

from softarm.pipeline.cell import Cell


def cycle_trial(
    cfg: Any,
    cell: Cell,
    model: Any,
    cycle: Any,
    backend: Any = None,
    settled: bool = False,
    mass_calibration: dict[str, float] | None = None,
    eject_residual: Any = None,
    release_timing: Any = None,
    gain_reference: Any = None,
) -> Any:
    """A :class:`~softarm.tasks.pick_and_place.CycleTrial` on a backend of ``cell`` with the
    object on the tray: the grip-scheduled tracking policy, the cycle's vacuum commands, and the
    cell's score attached to each record (the stack decides from measurements only).

    The first trial settles ``max(pick_and_place.settle_s, learning.settle_s)``, the later ones
    ``pick_and_place.settle_s`` (the arm rests between cycles as on the real cell); with
    ``settled`` (the arm's state was restored from before an interruption) every trial settles
    ``pick_and_place.settle_s``. ``backend`` defaults to a new one of ``cell`` with the object.
    ``mass_calibration`` is the mass estimator's (:mod:`softarm.pipeline.mass_calibration`);
    ``eject_residual`` the measured landing residual (:mod:`softarm.tasks.eject_landing`).
    ``release_timing`` the release feedforward's delay estimate
    (:mod:`softarm.control.release_timing`, shared by the trials). ``gain_reference`` the
    per-trial gain normalisation's reference (:mod:`softarm.control.trial_gain`, shared by the
    trials; a fresh one if None).
    """
    from softarm.tasks import learning as lt
    from softarm.tasks import pick_and_place as pp
    from softarm.tasks import track_experiment as te
    from softarm.tasks.cycle import mass_unknown

    if backend is None:
        backend = cell.backend(with_object=True)
    first_settle = max(cfg.pick_and_place.settle_s, cfg.learning.settle_s)
    started = [settled]

    def reset(sp: Any, settle: float, index: int) -> Any:
        s = settle if started[0] else first_settle
        started[0] = True
        return cell.reset(backend, sp, s, index)

    fb = te.feedback_config(cfg, model)
    tracking = lt.TrackingTrial(
        backend,
        model,
        fb,
        cycle.trajectory,
        settle_s=cfg.pick_and_place.settle_s,
        p_max_bar=cfg.safety.max_pressure_bar,
        reset=reset,
        observer=cell.observer(backend),
        vacuum=cycle.vacuum,
        make_policy=pp.policy_factory(
            cfg,
            model,
            fb,
            cycle,
            mass_calibration,
            eject_residual=eject_residual,
            release_timing=release_timing,
            gain_reference=gain_reference,
        ),
        gain_reference=gain_reference,  # the plain policy's (mass_schedule "planned")
    )
    ppc = cfg.pick_and_place
    return pp.CycleTrial(
        tracking,
        cycle,
        grip_on_bar=ppc.grip_on_bar,
        grip_off_bar=ppc.grip_off_bar,
        score=lambda: cell.score(backend),
        unlearnt_seal=mass_unknown(cfg),
    )
