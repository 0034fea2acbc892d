r"""Step: the valves' fill and vent rate limits, measured (issue #16; ``RUN/valves/``).

Experiment (open loop, on the backend boundary): the arm holds its upright rest pose
:math:`(\alpha, \beta) = (0, 0)` with the static :math:`(\Delta p_\alpha, \Delta p_\beta)` of the
identified model at the low end of ``arm.pbar_range_bar``, while p̄ steps ``CYCLES`` times
between a low and a high level, each held 1.5 × (high − low) / (the slower stated rate) plus
``SETTLE_S``. All three bellows therefore step together
(no torque from the step itself: the levers sum to zero), every step far beyond what the 1 kHz
pressure loops can follow, so their valves open fully and the pressures move at the valves'
capacity. Levels:

* high: ``safety.max_pressure_bar − learning.constraint_margin_bar`` for the highest bellows;
* low: ``LOW_BELOW_RANGE_BAR`` below the low end of ``arm.pbar_range_bar`` (at least
  ``LOW_MIN_BAR``), so that the venting is seen down to the lowest level the stack commands
  (the lowest bellows sits at p̄) before the loops leave saturation.

The supervisor (pressure clamp, angle limits) watches the run as in every experiment. The 50 Hz
pressures and valve commands go to :func:`softarm.sysid.valve_rates.estimate_valve_rates` with
the stated rates (``learning.valve_fill_rate_bar_s``, ``learning.valve_rate_bar_s``) as the
prior. Files: ``valve_rates.json`` (:class:`softarm.model.valve_rates.ValveRates`),
``valve_steps.h5`` (the run log), ``metrics.json``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from softarm.model.valve_rates import ValveRates
from softarm.pipeline.cell import Cell, StepResult
from softarm.pipeline.errors import RunFailedError

CYCLES = 6  # up/down step pairs (the filling is fully open for only a few samples per step)
SETTLE_S = 0.15  # the loops settle within ~0.15 s after reaching a level
LOW_BELOW_RANGE_BAR = 0.5
LOW_MIN_BAR = 0.2
FILE = "valve_rates.json"


def stated_rates(cfg: Any) -> ValveRates:
    """The user's statement (prior and fallback); venting 0 (none stated) → the filling one."""
    ls = cfg.learning
    vent = ls.valve_rate_bar_s if ls.valve_rate_bar_s > 0 else ls.valve_fill_rate_bar_s
    return ValveRates.stated(ls.valve_fill_rate_bar_s, vent)


class _StepPolicy:
    """Open-loop setpoints ξ(p̄_n, Δp_α0, Δp_β0) for :func:`softarm.runner.run`."""

    def __init__(self, setpoints: np.ndarray) -> None:
        self.sp = setpoints

    def command(self, n: int, t: float, meas: Any) -> tuple[Any, dict[str, float]]:
        from softarm.backends.base import Command

        return Command(self.sp[n].copy()), {"pbar_sp_bar": float(self.sp[n].min())}


def step_design(cfg: Any, model: Any) -> tuple[np.ndarray, dict[str, Any]]:
    """The setpoint sequence [bar], shape (K, 3), and its levels (module docstring)."""
    from softarm.allocation import BellowsGeometry, xi
    from softarm.arm_spec import gravity_direction
    from softarm.control.feedforward import static_hold_dp

    geo = BellowsGeometry(cfg.arm.bellows_angles_deg)
    p_lo_range = float(cfg.arm.pbar_range_bar[0])
    dpa, dpb = static_hold_dp(
        model, 0.0, 0.0, p_lo_range, 0.0, gravity_dir=gravity_direction(cfg.arm.orientation)
    )
    spread = float(np.max(xi(0.0, dpa, dpb, geo)))  # highest bellows above p̄
    hi = cfg.safety.max_pressure_bar - cfg.learning.constraint_margin_bar - spread
    lo = max(LOW_MIN_BAR, p_lo_range - LOW_BELOW_RANGE_BAR)
    if not hi > lo + 0.2:
        raise RunFailedError(
            f"valve steps: no room between p̄ {lo:.2f} and {hi:.2f} bar "
            "(safety.max_pressure_bar too close to arm.pbar_range_bar)"
        )
    prior = stated_rates(cfg)  # each level held 1.5× the stated time of the step, plus settling
    slowest = min(prior.fill[0].r0_bar_s, prior.vent[0].r0_bar_s)
    hold_s = 1.5 * (hi - lo) / slowest + SETTLE_S
    n_hold = max(2, round(hold_s / cfg.timing.outer_dt_s))
    pbar = np.concatenate([np.full(n_hold, p_lo_range)] + [np.repeat([hi, lo], n_hold)] * CYCLES)
    pbar = np.append(pbar, np.full(n_hold, p_lo_range))
    sp = np.column_stack(xi(pbar, dpa, dpb, geo))
    levels = {"pbar_low_bar": lo, "pbar_high_bar": hi, "dp_bar": [float(dpa), float(dpb)],
              "hold_s": n_hold * cfg.timing.outer_dt_s}  # fmt: skip
    return sp, levels


def identify_valves(cfg: Any, cell: Cell, model: Any) -> StepResult:
    """Run the step experiment on ``cell`` and identify the rates (module docstring)."""
    from softarm.runner import run
    from softarm.supervisor import State, Supervisor, SupervisorConfig
    from softarm.sysid.valve_rates import estimate_valve_rates

    t0 = time.perf_counter()
    sp, levels = step_design(cfg, model)
    dt = cfg.timing.outer_dt_s
    backend = cell.backend()
    sup = Supervisor(SupervisorConfig(max_pressure_bar=cfg.safety.max_pressure_bar, outer_dt_s=dt))
    try:
        log = run(backend, _StepPolicy(sp), sp.shape[0], sp[0], cfg.learning.settle_s,
                  supervisor=sup)  # fmt: skip
    finally:
        backend.close()
    if sup.state is State.STOPPED:
        raise RunFailedError(f"valve steps: protective stop ({sup.stop_reason})")
    prior = stated_rates(cfg)
    rates = estimate_valve_rates(
        log.measured["p_bar"],
        log.measured["valve_command"],
        dt,
        prior,
        metadata={"experiment": "common-mode p̄ steps", **levels, "cycles": CYCLES},
    )
    res = StepResult("valves", {}, value=rates)
    res.files[FILE] = rates.save
    res.signals["valve_steps"] = (log, {"experiment": "valve_steps"})
    span = (float(cfg.arm.pbar_range_bar[0]), cfg.safety.max_pressure_bar)
    res.metrics = {
        **rates.record(),
        "min_rate_bar_s": {d: rates.min_rate(d, *span) for d in ("fill", "vent")},
        "stated_bar_s": {"fill": prior.fill[0].r0_bar_s, "vent": prior.vent[0].r0_bar_s},
        "seconds": time.perf_counter() - t0,
    }
    return res


def rates_for(
    cfg: Any, cell: Cell, model: Any, run_dir: Path, given: Path | None = None
) -> ValveRates | None:
    """The rate limits a learning step uses: None without ``learning.constraints`` (nothing
    uses them); else ``given`` (a file or a run's ``valves/``), else the ones measured before in
    ``run_dir/valves``, else measured now on ``cell`` into it (the stage of this module)."""
    if not cfg.learning.constraints:
        return None
    if given is not None:
        return load_valve_rates(given)
    out = run_dir / "valves"
    if (out / FILE).is_file():
        return load_valve_rates(out)
    from softarm.pipeline.cell import save_result

    res = identify_valves(cfg, cell, model)
    save_result(res, out)
    rates: ValveRates = res.value
    return rates


def load_valve_rates(path: Path) -> ValveRates:
    """``valve_rates.json`` (a run's ``valves/`` directory or the file itself)."""
    from softarm.pipeline.errors import UserError

    f = path / FILE if path.is_dir() else path
    try:
        return ValveRates.load(f)
    except ValueError as exc:
        raise UserError(f"--valve-rates: {exc}") from None
