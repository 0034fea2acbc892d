"""The simulated pick-and-place cell: the twin with the object on the tray, the physical judge
and the cycle trial of the stack (used by ``softarm pick-and-place`` and the fault matrix).

Simulation-side glue: it joins the twin's ground truth (success judgement) to the control-side
tasks, which never see it.
"""

from __future__ import annotations

from typing import Any


def cell_config(cfg: Any) -> Any:
    """The config with the twin's scene moved to the task's pick/place locations and mass."""
    from softarm.tasks.cycle import object_mass_kg

    pp = cfg.pick_and_place
    scene = cfg.twin.scene.model_copy(
        update={
            "pick_alpha_deg": pp.pick_alpha_deg,
            "pick_beta_deg": pp.pick_beta_deg,
            "place_alpha_deg": pp.place_alpha_deg,
            "place_beta_deg": pp.place_beta_deg,
            "object_mass_kg": object_mass_kg(cfg),
        }
    )
    return cfg.model_copy(update={"twin": cfg.twin.model_copy(update={"scene": scene})})


class SimCell:
    """The simulated cell: one backend with the object on the tray, a judge, trial factory."""

    def __init__(self, cfg: Any, seed: int, lpv: Any, cycle: Any) -> None:
        from softarm.backends.sim import SimBackend
        from softarm.runner import sim_observer
        from softarm.tasks import learning as lt
        from softarm.tasks import pick_and_place as pp
        from softarm.tasks import track_experiment as te
        from softarm.twin.scene import judge

        tcfg = cell_config(cfg)
        self.backend = SimBackend(tcfg, seed=seed)
        self.backend.place_object(True)
        first_settle = max(cfg.pick_and_place.settle_s, cfg.learning.settle_s)
        started = [False]

        def reset(sp: Any, settle: float, index: int) -> Any:
            s = settle if started[0] else first_settle
            started[0] = True
            return self.backend.reset(sp, s, trial=index, keep_state=True)

        def judged() -> pp.Judgement:
            o = judge(self.backend.d, tcfg.twin, self.backend.sealed_once)
            return pp.Judgement(o.success, o.cause, o.landing_offset_m)

        fb = te.feedback_config(cfg, lpv)
        tracking = lt.TrackingTrial(
            self.backend,
            lpv,
            fb,
            cycle.trajectory,
            settle_s=cfg.pick_and_place.settle_s,
            p_max_bar=cfg.safety.max_pressure_bar,
            reset=reset,
            observer=sim_observer(self.backend),
            vacuum=cycle.vacuum,
            make_policy=pp.policy_factory(cfg, lpv, fb, cycle),
        )
        self.trial = pp.CycleTrial(tracking, cycle, judged)
        self.fb = fb
