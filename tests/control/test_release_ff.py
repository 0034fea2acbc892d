"""The release-synchronised feedforward: weights checked on an independent RK4 plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _control_standin import AxisPlant, StandInModel

from softarm.control.release_bound import release_torque_nm
from softarm.control.release_ff import ReleaseDesign, release_sensitivity, release_weights
from softarm.control.release_timing import ReleaseTiming

MODEL = StandInModel()
DT = 0.02
PBAR = 1.1
LOAD = 0.2


def _peak_after_release(weights: ReleaseDesign | None, delay_s: float, late: int = 1) -> float:
    return max(abs(v) for v in _release_run(weights, delay_s, late).values())


def _release_run(weights: ReleaseDesign | None, delay_s: float, late: int = 1) -> dict[int, float]:
    """β [°] at the period ends over 6 periods of the stand-in β axis (RK4, no feedback)
    holding β = 0 with LOAD that leaves ``delay_s`` after the command of step 0; the load's
    share of the command is removed by ``weights`` or, without them, all at once at step
    ``late`` (as a measured grip)."""
    p = MODEL.axis_params("beta", PBAR)
    g_link = MODEL.link_mass_kg / 2 * 9.81 * MODEL.radius_m
    g_load = g_link + LOAD * 9.81 * MODEL.radius_m
    plant = AxisPlant(p, MODEL.inertia(LOAD), gravity_nm=g_load, dt=DT, substeps=400)
    plant.x[2] = g_load
    share = (g_load - g_link) / p.eta  # the load's part of the command [bar]
    ends = {-2: 0.0}  # β [°] at the end of period n (period n starts at n·dt)
    for n in range(-1, 5):
        w = weights.weight(n) if weights is not None else float(n >= late)
        u = g_load / p.eta - w * share
        if n == 0:  # the release inside the period: split it at delay_s
            plant.dt, plant.substeps = delay_s, max(1, round(400 * delay_s / DT))
            if delay_s > 0:
                plant.step(u)
            plant.G, plant.J = g_link, MODEL.inertia(0.0)
            plant.dt, plant.substeps = DT - delay_s, max(1, round(400 * (DT - delay_s) / DT))
            plant.step(u)
            plant.dt, plant.substeps = DT, 400
        else:
            plant.step(u)
        ends[n] = math.degrees(plant.theta)
    return ends


def _design(delay_s: float) -> ReleaseDesign:
    tau = release_torque_nm(MODEL, 0.5, 0.0, PBAR, LOAD)["beta"]
    return release_weights(MODEL, "beta", PBAR, LOAD, DT, delay_s, tau)


@pytest.mark.parametrize("delay_s", [0.0, 0.003, 0.01])
def test_designed_weights_cut_the_release_excursion(delay_s: float) -> None:
    # the stand-in's lag T = 19 ms: the removal at the measured grip (a period late) leaves the
    # bellows pushing for ~20 ms after the load is gone; the design leaves a small fraction
    design = _design(delay_s)
    late = _peak_after_release(None, delay_s, late=1)
    step = _peak_after_release(None, delay_s, late=0)
    got = _peak_after_release(design, delay_s)
    assert late > 1.0
    assert got < 0.2 * late
    assert got < step


def test_design_residual_agrees_with_the_independent_plant() -> None:
    # the design's own prediction for the plain step equals what RK4 makes of it: the step's
    # predicted RMS is well above the optimum's, and the RK4 peaks rank the same way
    design = _design(0.003)
    assert design.residual_deg < 0.5 * design.step_residual_deg
    assert _peak_after_release(design, 0.003) < _peak_after_release(None, 0.003, late=0)


def test_weights_tend_to_the_step_when_lag_matches_delay() -> None:
    # a pressure lag equal to the release delay: the whole step at the ejection command
    class Fast(StandInModel):
        def axis_params(self, axis, pbar_bar):  # type: ignore[no-untyped-def]
            p = super().axis_params(axis, pbar_bar)
            return type(p)(eta=p.eta, T=0.003, d=p.d, k=p.k)

    d = release_weights(Fast(), "beta", PBAR, LOAD, DT, 0.003)
    assert d.weight(0) == pytest.approx(1.0, abs=0.1)
    assert d.weight(-2) == 0.0 and d.weight(3) == 1.0
    assert abs(d.weight(-1)) < 0.1


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"delay_s": -0.021}, "release delay"),
        ({"delay_s": 0.05}, "release delay"),
        ({"delay_s": math.nan}, "release delay"),
        ({"mass_kg": -1.0}, "mass_kg"),
    ],
)
def test_bad_inputs_name_the_field(kw: dict[str, float], match: str) -> None:
    args = {"mass_kg": LOAD, "delay_s": 0.003} | kw
    with pytest.raises(ValueError, match=match):
        release_weights(MODEL, "beta", PBAR, args["mass_kg"], DT, args["delay_s"])


def test_weights_are_finite_and_bounded() -> None:
    for delay in np.linspace(0.0, 0.04, 5):
        d = release_weights(MODEL, "beta", PBAR, LOAD, DT, float(delay))
        assert all(math.isfinite(w) and -1.0 < w < 3.0 for w in d.weights)


def test_sensitivity_matches_the_independent_plant() -> None:
    # Δ²e = e(dt) − 2 e(0) + e(−dt), e = −β, with the design's weights held and the true release
    # 1 ms later or earlier: the RK4 slope agrees with the model's sensitivity to 10 %
    design = _design(0.003)
    tau = release_torque_nm(MODEL, 0.5, 0.0, PBAR, LOAD)["beta"]

    def d2e(delay: float) -> float:
        th = _release_run(design, delay)
        return -math.radians(th[0] - 2.0 * th[-1] + th[-2])

    slope = (d2e(0.004) - d2e(0.002)) / 0.002
    pred, got = release_sensitivity(MODEL, "beta", PBAR, design, LOAD, DT, (0.0, 0.0, 0.0), tau)
    assert pred == pytest.approx(d2e(0.003), rel=0.02, abs=1e-6)
    assert slope > 0.0  # a later release than designed: the bellows drop first, the arm sags
    assert got == pytest.approx(slope, rel=0.1)


def test_timing_update_converges_on_a_mismatched_release() -> None:
    # the release really happens 2 ms before the belief: Newton steps from the RK4 plant's
    # measured Δ²e bring the estimate within 0.3 ms of it in a few trials
    true_delay, timing = 0.001, ReleaseTiming(0.005)
    tau = release_torque_nm(MODEL, 0.5, 0.0, PBAR, LOAD)["beta"]
    for _ in range(6):
        design = _design(timing.delay_s)
        th = _release_run(design, true_delay)
        d2e = -math.radians(th[0] - 2.0 * th[-1] + th[-2])
        pred, sens = release_sensitivity(MODEL, "beta", PBAR, design, LOAD, DT, (0,) * 3, tau)
        timing.update(d2e, sens, pred)
    assert timing.delay_s == pytest.approx(true_delay, abs=3e-4)
    assert len(timing.history) == 6


def test_timing_steps_are_bounded_and_frozen_estimates_stay() -> None:
    t = ReleaseTiming(0.003, max_step_s=0.002)
    assert t.update(1.0, 1.0) == pytest.approx(0.005)  # huge error: one bounded step
    assert t.update(math.nan, 1.0) == pytest.approx(0.005)  # no information: unchanged
    f = ReleaseTiming(0.003, frozen=True)
    assert f.update(1.0, 1.0) == 0.003 and f.history == []
    with pytest.raises(ValueError, match="release_delay_s"):
        ReleaseTiming(0.5)
