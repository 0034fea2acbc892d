"""The per-trial gain normalisation in the constrained update's rows (GainScaling).

From the switch sample s on, the next trial commands (1 + g)Δp_k − gΔp_s with |g| ≤ r. The rows
of g = ±r (the second only from s on) must hold every limit for the command of every factor in
between, where the rows without the scaling let the normalised command exceed them; before s
nothing changes.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.ilc.test_ilc_constrained import AXES, DT, N, loops, problem

from softarm.ilc.constrained import ActuationLimits, ConstrainedNormOptimalILC
from softarm.ilc.constrained_rows import GainScaling, constraint_rows

PBAR = np.full(N, 1.0)
SWITCH = N // 4
R = 0.1


def test_the_scaling_map_is_the_normalised_command() -> None:
    gs = GainScaling(SWITCH, R)
    v = np.random.default_rng(0).standard_normal(N)
    for g in (R, -R, 0.03):
        c = gs.commands({"alpha": v}, g)["alpha"]
        assert np.allclose(gs.matrix(N, g) @ v, c, atol=1e-15)
        assert np.array_equal(c[: SWITCH + 1], v[: SWITCH + 1])  # continuous at the switch
        assert np.allclose(c[SWITCH:] - v[SWITCH], (1 + g) * (v[SWITCH:] - v[SWITCH]))
    with pytest.raises(ValueError, match="max_rel"):
        GainScaling(3, 0.0)


def test_rows_before_the_switch_are_not_repeated() -> None:
    _, _, dp, _ = problem(1)
    plain = ActuationLimits(PBAR, 2.5, 1.5, 2.0, 0.0, DT, 5.0)
    scaled = dataclasses.replace(plain, gain_scaling=GainScaling(SWITCH, R))
    a, b = constraint_rows(plain, dp, AXES), constraint_rows(scaled, dp, AXES)
    before = b.sample() < SWITCH
    assert np.count_nonzero(before) == np.count_nonzero(a.sample() < SWITCH)
    assert b.m > a.m  # from the switch on, the rows of both factors


@pytest.mark.parametrize("seed", [2, 3])
def test_the_update_holds_the_limits_for_every_normalised_command(seed: int) -> None:
    lp = loops()
    u, e, dp, w = problem(seed)
    plain = ActuationLimits(PBAR, 2.5, 1.5, 2.0, 0.0, DT, 5.0)
    scaled = dataclasses.replace(plain, gain_scaling=GainScaling(SWITCH, R))

    def excess(lim: ActuationLimits) -> dict[float, float]:
        c = ConstrainedNormOptimalILC(lp, lim, "piqp", tol=1e-10)
        st = c.update(u, e, dp, w)
        assert st.active
        pred = c.predict(dp, {a: st.corrections[a] - u[a] for a in AXES})
        gs = GainScaling(SWITCH, R)
        return {
            g: max(plain.violation(gs.commands(pred, g)).values()) for g in np.linspace(-R, R, 9)
        }

    with_rows, without = excess(scaled), excess(plain)
    assert max(with_rows.values()) <= 1e-7  # every factor within the clip: within the limits
    assert max(without.values()) > 1e-3  # the plain rows: the scaled command exceeds them


def test_the_learning_settings_choose_the_factors_the_rows_cover(tmp_path: Path) -> None:
    from tests.test_track_cli import _model

    from softarm.control.feedback import FeedbackConfig
    from softarm.model.lpv import LPVModel
    from softarm.simconfig import load_config
    from softarm.tasks import learning as lt
    from softarm.tasks.tracking import gain_window

    model = LPVModel.load(_model(Path(tmp_path) / "model.json"))

    def limits(*sets: str) -> tuple[ActuationLimits, Any]:
        cfg = load_config(overrides=list(sets)).stack()
        traj, _ = lt.task_trajectory("return", model, cfg)
        fb = FeedbackConfig(1.0, 1.0, trial_gain_max_rel=cfg.control.trial_gain_max_rel)
        return lt.actuation_limits(traj, fb, cfg.learning, 3.0), traj

    lim, _ = limits("control.trial_gain_max_rel=0.1")
    assert lim.gain_scaling is None  # by default the plan's factor only
    lim, traj = limits("control.trial_gain_max_rel=0.1", "learning.constraint_gain_rel=0.05")
    window = gain_window(traj)
    assert window is not None and lim.gain_scaling == GainScaling(window[1], 0.05)
    lim, _ = limits("control.trial_gain_max_rel=0.02", "learning.constraint_gain_rel=0.05")
    assert lim.gain_scaling is not None and lim.gain_scaling.max_rel == 0.02  # at most the clip
    lim, _ = limits("learning.constraint_gain_rel=0.05")
    assert lim.gain_scaling is None  # no normalisation, nothing to cover
