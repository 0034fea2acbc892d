r"""The ejection boost of the pick-and-place cycle built from the stack's configuration
(``control.eject_boost``, :mod:`softarm.control.eject_boost`, docs/feedback.md).

The window covers the cycle's place dwell, (E) and release hold: the whole boost from the first
sample of ``place_dwell`` to the end of ``release``, the ramps of ``control.eject_boost_ramp_s``
over the carry's last samples and the release hold's last ones. The boosted crossover is
computed once per identified model (≈ 2 s, the bisection of
:func:`softarm.control.margins.crossover_for_grid_margins`) on the grid of the stability table
(:func:`softarm.tasks.track_experiment.mass_grid_kg`, the loop delay of
:func:`softarm.tasks.track_experiment.delay_samples`).
"""

from __future__ import annotations

from typing import Any

from softarm.config import ConfigError, StackConfig
from softarm.control.closed_loop import DiscreteClosedLoop, nominal_pbar_bar, realised_closed_loop
from softarm.control.eject_boost import BoostedConfigs, BoostWindow, boost_crossover
from softarm.control.eject_boost_imc import DeviationBoost
from softarm.control.feedback import FeedbackConfig, FeedbackController, LPVModelLike
from softarm.control.trajectories import Trajectory
from softarm.control.tuning import transport_delay_s
from softarm.model.params import AXES

# (model, settings) → (model, ω_c, ω_E): one model at a time, as the grid-margin crossover
_CACHE: dict[tuple[Any, ...], tuple[object, float, float]] = {}


def boost_crossovers(cfg: StackConfig, model: LPVModelLike) -> tuple[float, float]:
    """(ω_c, ω_E) [rad/s]: the cycle's crossover and the boosted one (ω_E = ω_c without a
    boost)."""
    from softarm.tasks import track_experiment as te

    base = te.crossover_rad_s(cfg, model)
    c = cfg.control
    if c.eject_boost == "none":
        return base, base
    dt = 1.0 / cfg.timing.outer_rate_hz
    key = (id(model), c.model_dump_json(), dt, cfg.learning.mass_max_kg, cfg.arm.load_mass_kg)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is model:
        return hit[1], hit[2]
    w = boost_crossover(
        model,
        te.margin_base_config(cfg),
        base,
        phase_margin_deg=c.eject_phase_margin_deg,
        gain_margin_db=c.eject_gain_margin_db,
        masses_kg=te.mass_grid_kg(cfg),
        delay_samples=te.delay_samples(cfg, model),
        crossover_max_rad_s=c.eject_crossover_max_rad_s,
        pbar_nominal_bar=nominal_pbar_bar(model),
    )
    _CACHE.clear()
    _CACHE[key] = (model, base, w)
    return base, w


def boost_window(cfg: StackConfig, model: LPVModelLike, traj: Trajectory) -> BoostWindow | None:
    """The window of ``traj`` (a pick-and-place cycle) for ``cfg``; None when
    ``control.eject_boost`` is ``none`` or the boost would not raise the gain.

    Raises
    ------
    ConfigError
        The cycle's release hold is shorter than ``control.eject_boost_ramp_s`` (the CLI
        reports it as a bad setting, exit 2).
    """
    if cfg.control.eject_boost == "none":
        return None
    base, w = boost_crossovers(cfg, model)
    if w <= base:
        return None
    ramp = max(1, round(cfg.control.eject_boost_ramp_s / traj.dt_s))
    start, stop = traj.phase("place_dwell").start, traj.phase("release").stop
    release = traj.phase("release")
    if release.stop - release.start < ramp:
        raise ConfigError(
            f"control.eject_boost_ramp_s = {cfg.control.eject_boost_ramp_s:g} s is longer than "
            f"the cycle's release hold ({(release.stop - release.start) * traj.dt_s:g} s); "
            "shorten it or lengthen pick_and_place's release hold"
        )
    return BoostWindow(start, stop, w / base, ramp)


def boost_summary(cfg: StackConfig, model: LPVModelLike, fb: FeedbackConfig) -> dict[str, Any]:
    """What the run records of the boost: the rule, both crossovers, the ratio and margins."""
    base, w = boost_crossovers(cfg, model)
    c = cfg.control
    return {
        "rule": c.eject_boost,
        "crossover_rad_s": base,
        "eject_crossover_rad_s": w,
        "ratio": w / base,
        "phase_margin_deg": c.eject_phase_margin_deg,
        "gain_margin_db": c.eject_gain_margin_db,
        "ramp_s": c.eject_boost_ramp_s,
        "kappa": [fb.kappa_alpha, fb.kappa_beta],
    }


class LoopBoost:
    """``control.eject_boost_path: loop``: the controller's κ times the window's factor."""

    def __init__(self, fb: FeedbackConfig, window: BoostWindow) -> None:
        self.window = window
        self.configs = BoostedConfigs(fb, window)

    def install(self, controller: FeedbackController) -> Any:
        """The controller the policy uses (the same one; its configuration changes per step)."""
        return controller

    def at_step(self, controller: Any, k: int) -> None:
        """Before the command of sample ``k``."""
        controller.config = self.configs.at(k)


class DeviationPath:
    """``control.eject_boost_path: deviation``: the boost on ŷ − y
    (:class:`softarm.control.eject_boost_imc.DeviationBoost`, one per policy)."""

    def __init__(self, window: BoostWindow, nominal: dict[str, DiscreteClosedLoop]) -> None:
        self.window = window
        self.nominal = nominal

    def install(self, controller: FeedbackController) -> Any:
        """A new :class:`DeviationBoost` around ``controller``."""
        return DeviationBoost(controller, self.window, self.nominal)

    def at_step(self, controller: Any, k: int) -> None:
        """Before the command of sample ``k``."""
        controller.k = k


def make_boost(
    cfg: StackConfig, model: LPVModelLike, fb: FeedbackConfig, traj: Trajectory
) -> LoopBoost | DeviationPath | None:
    """The boost of the cycle ``traj`` (None without one), on the path of
    ``control.eject_boost_path``; the deviation path predicts with the learning's nominal loop
    (p̄ mid-range, m = 0, the model's transport delay in whole samples)."""
    window = boost_window(cfg, model, traj)
    if window is None:
        return None
    if cfg.control.eject_boost_path == "loop":
        return LoopBoost(fb, window)
    p, d = nominal_pbar_bar(model), round(transport_delay_s(model) / fb.dt_s)
    nominal: dict[str, DiscreteClosedLoop] = {
        a: realised_closed_loop(model, fb, a, p, 0.0, d) for a in AXES
    }
    return DeviationPath(window, nominal)
