"""Crossover from a phase margin with the identified lag and transport delay."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest

from softarm.control.tuning import crossover_for_phase_margin
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

KW = {"tau_f_s": 0.01, "dt_s": 0.02, "measurement_delay_s": 0.005}


def _model(T: float = 0.0032, tau: float = 0.0) -> LPVModel:
    ax = AxisModel(
        eta=ParamPolynomial((8.0,)),
        T=ParamPolynomial((T,)),
        d=ParamPolynomial((0.15,)),
        k=ParamPolynomial((1.0, 9.0)),
    )
    return replace(LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax), transport_delay_s=tau)


def _margin(w: float, T: float, tau: float) -> float:
    dead = tau + KW["measurement_delay_s"] + KW["dt_s"] / 2
    return 90 - math.degrees(math.atan(w * T) + math.atan(w * KW["tau_f_s"]) + w * dead)


def test_default_twin_keeps_its_10_rad_s() -> None:
    """The default twin's identified lag (T ≈ 3.2 ms, no transport delay) under the paper's
    rule (``control.crossover_rule=phase_margin``): 50° allows more than the 10 rad/s bound, so
    the stack keeps 10 rad/s exactly (74° alone would give it within 1 %)."""
    from softarm.config import load_stack_config as load_config
    from softarm.tasks.track_experiment import crossover_rad_s

    assert crossover_for_phase_margin(_model(), 50.0, **KW) > 20.0
    paper = load_config(overrides=["control.crossover_rule=phase_margin"])
    assert crossover_rad_s(paper, _model()) == 10.0
    assert crossover_for_phase_margin(_model(), 74.0, **KW) == pytest.approx(10.0, rel=0.01)
    assert crossover_rad_s(paper, _model(tau=0.1)) == pytest.approx(5.2, rel=0.05)


@pytest.mark.parametrize("tau", [0.0, 0.1, 0.3, 0.6])
def test_the_margin_is_met_at_the_gain_crossover(tau: float) -> None:
    """κη = ω√(1+ω²T²)√(1+ω²τ_f²) puts |L(iω)| = 1 at ω, where the margin equals the target."""
    T = 0.0032
    wc = crossover_for_phase_margin(_model(T, tau), 60.0, **KW)
    # the gain crossover ω of κη: solve κη = ω √(1+ω²T²) √(1+ω²τ_f²) by fixed point
    w = wc
    for _ in range(100):
        w = wc / (math.sqrt(1 + (w * T) ** 2) * math.sqrt(1 + (w * KW["tau_f_s"]) ** 2))
    assert _margin(w, T, tau) == pytest.approx(60.0, abs=1e-6)


def test_longer_delay_lower_crossover_and_bad_margin() -> None:
    ws = [crossover_for_phase_margin(_model(tau=t), 60.0, **KW) for t in (0.0, 0.1, 0.3, 0.6)]
    assert all(a > b for a, b in itertools.pairwise(ws))
    assert ws[2] == pytest.approx(math.radians(30.0) / 0.315, rel=0.05)  # ≈ 30° of dead time
    with pytest.raises(ValueError, match="phase_margin_deg"):
        crossover_for_phase_margin(_model(), 90.0, **KW)
