"""The controller's output limit from the bellows limit (softarm.control.dp_region, feedback)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _control_standin import AxisPlant, StandInModel
from typer.testing import CliRunner

from softarm.allocation import BellowsGeometry, max_pressure
from softarm.cli import app
from softarm.control.dp_region import dp_region
from softarm.control.feedback import FeedbackConfig, FeedbackController
from softarm.ilc.constrained_rows import PAIRWISE
from softarm.simconfig import load_config
from softarm.tasks.track_experiment import feedback_config

MODEL = StandInModel()
GEOMETRIES = [
    BellowsGeometry(),
    BellowsGeometry((0.0, 100.0, 230.0)),
    BellowsGeometry((10, 140, 250)),
]
# the vertices and feet come from 2 × 2 solves: a few ulp of 3 bar
TOL = 1e-9


def test_paper_rows_are_the_hexagon_of_the_constrained_learning() -> None:
    reg = dp_region(BellowsGeometry(), 1.2, 3.0, 0.05)
    rows = {tuple(np.round(r, 12)) for r in reg.normals}
    assert rows == {tuple(np.round(s * r, 12)) for r in PAIRWISE for s in (1.0, -1.0)}
    assert np.allclose(reg.bounds, 3.0 - 1.2 - 0.05, rtol=0, atol=1e-15)
    lo, hi = reg.extent  # along α the face p_B − p_C = L: √3/2 L; along β: L
    assert hi == pytest.approx([math.sqrt(3) / 2 * 1.75, 1.75], abs=1e-12)
    assert lo == pytest.approx([-math.sqrt(3) / 2 * 1.75, -1.75], abs=1e-12)


@pytest.mark.parametrize("geometry", GEOMETRIES, ids=lambda g: str(g.angles_deg))
def test_projection_keeps_every_bellows_below_the_limit_and_is_the_nearest_point(
    geometry: BellowsGeometry,
) -> None:
    rng = np.random.default_rng(3)
    worst, moved = -math.inf, 0
    for _ in range(400):
        pbar, margin = rng.uniform(0.2, 1.6), rng.choice([0.0, 0.1])
        reg = dp_region(geometry, float(pbar), 3.0, float(margin))
        u = rng.normal(0.0, 2.5, 2)
        x = reg.project(u)
        worst = max(worst, float(max_pressure(pbar, *x, geometry)) - (3.0 - margin))
        if reg.contains(u):
            assert np.array_equal(x, u)
        else:
            moved += 1
            # nearest point of a convex polygon: (u − x)·(v − x) ≤ 0 for every vertex v
            assert np.max((reg.vertices - x) @ (u - x)) <= TOL
            # ... and on the boundary: some bellows at the limit
            assert float(max_pressure(pbar, *x, geometry)) == pytest.approx(3.0 - margin, abs=TOL)
        # every vertex is attainable: the limit is exact, not a conservative box
        assert np.max(max_pressure(pbar, *reg.vertices.T, geometry)) == pytest.approx(
            3.0 - margin, abs=TOL
        )
    assert worst <= TOL
    assert moved > 100  # the draws exercised the limit


def test_region_refuses_no_room_and_no_limit() -> None:
    with pytest.raises(ValueError, match=r"leaves no Δp below safety\.max_pressure_bar"):
        dp_region(BellowsGeometry(), 2.95, 3.0, 0.05)
    with pytest.raises(ValueError, match="pressure limit or a cap"):
        dp_region(BellowsGeometry(), 1.0, None, 0.0, None)


@pytest.mark.parametrize("geometry", GEOMETRIES, ids=lambda g: str(g.angles_deg))
def test_controller_never_commands_a_setpoint_above_the_limit(geometry: BellowsGeometry) -> None:
    """Random references, measurements, feedforward and p̄ on a controller with the bellows limit
    only: ξ(p̄, Δp) of every output is ≤ p_max − margin; without the limit it would not be."""
    cfg = FeedbackConfig(
        dp_limit_bar=None, p_max_bar=3.0, pressure_margin_bar=0.05, bellows=geometry
    )
    ctrl = FeedbackController(MODEL, cfg)
    rng = np.random.default_rng(7)
    state, worst, over = ctrl.initial_state(), -math.inf, 0
    for _ in range(600):
        pbar = float(rng.uniform(0.8, 1.4))
        ref = tuple(rng.normal(0.0, 0.5, 2))
        ff = tuple(rng.normal(0.0, 0.8, 2))
        state, dp, info = ctrl.step(state, ref, (0.0, 0.0), pbar, 0.1, ff)  # type: ignore[arg-type]
        worst = max(worst, float(max_pressure(pbar, *dp, geometry)) - 2.95)
        over += float(max_pressure(pbar, *info.dp_unsat_bar, geometry)) > 2.95
    assert worst <= TOL
    assert over > 100


def test_with_only_the_cap_it_is_the_old_per_axis_clip() -> None:
    """A cap inside the bellows limit (p_max 50 bar) behaves as the old box |Δp_i| ≤ cap."""
    cfg = FeedbackConfig(dp_limit_bar=0.7, p_max_bar=50.0)
    ctrl = FeedbackController(MODEL, cfg)
    rng = np.random.default_rng(11)
    state, clipped = ctrl.initial_state(), 0
    for _ in range(300):
        ref = tuple(rng.normal(0.0, 1.0, 2))
        state, dp, info = ctrl.step(state, ref, (0.0, 0.0), 1.1, 0.0)  # type: ignore[arg-type]
        assert dp == pytest.approx(tuple(np.clip(info.dp_unsat_bar, -0.7, 0.7)), abs=1e-12)
        assert all(abs(i) <= 0.7 + 1e-12 for i in info.integ_bar)
        clipped += any(info.saturated)
    assert clipped > 50


def _alpha_run(
    cfg: FeedbackConfig, refs: list[float]
) -> tuple[list[float], list[float], list[float]]:
    """α loop on the stand-in plant at p̄ = 1.2 bar, 250 steps (5 s) per reference."""
    ctrl = FeedbackController(MODEL, cfg)
    plant = AxisPlant(MODEL.axis_params("alpha", 1.2), MODEL.inertia(0.0))
    state, y, ys, dps, integs = ctrl.initial_state(), 0.0, [], [], []
    for r in refs:
        for _ in range(250):
            state, dp, info = ctrl.step(state, (r, 0.0), (y, 0.0), 1.2, 0.0)
            y = plant.step(dp[0])
            ys.append(y)
            dps.append(dp[0])
            integs.append(info.integ_bar[0])
    return ys, dps, integs


def test_hexagon_holds_a_pose_the_old_box_cannot_and_its_anti_windup_recovers() -> None:
    """p̄ = 1.2 bar, p_max 3 bar: the α reach is √3/2 (3 − 1.2) = 1.559 bar. A pose whose hold
    needs 1.53 bar (the gain-30 arm's pick needs 1.49–1.50) is reached with the derived limit and
    not with the old 1.5 bar box; a pose out of reach saturates at the reach with the integrator
    within it; after it the axis recovers to a reachable pose."""
    prm = MODEL.axis_params("alpha", 1.2)
    reach = math.sqrt(3.0) / 2.0 * 1.8
    r_need = 1.53 * prm.eta / prm.k  # η Δp = k θ at rest
    hexagon = FeedbackConfig(dp_limit_bar=None, p_max_bar=3.0)
    ys, dps, integs = _alpha_run(hexagon, [r_need, 2.0, 0.2])
    assert abs(ys[249] - r_need) < 1e-3
    old = _alpha_run(FeedbackConfig(dp_limit_bar=1.5), [r_need])[0]
    assert old[249] < r_need - 0.02  # 1.5 bar holds at most η/k·1.5 = r_need − 0.025 rad
    assert max(dps) <= reach + 1e-12 and max(integs) <= reach + 1e-12
    assert max(dps[250:500]) > 1.5  # beyond the old box
    assert abs(ys[-1] - 0.2) < 0.01


def test_stack_controller_takes_the_limit_from_the_arm_description() -> None:
    cfg = load_config(overrides=["arm.bellows_angles_deg=[0, 100, 230]"]).stack()
    fb = feedback_config(cfg, MODEL)  # type: ignore[arg-type]
    assert fb.dp_limit_bar is None and fb.p_max_bar == cfg.safety.max_pressure_bar
    assert fb.pressure_margin_bar == cfg.control.pressure_margin_bar
    assert fb.bellows.angles_deg == (0.0, 100.0, 230.0)
    capped = feedback_config(load_config(overrides=["control.dp_limit_bar=1.2"]).stack(), MODEL)  # type: ignore[arg-type]
    assert capped.dp_limit_bar == 1.2


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"dp_limit_bar": None, "p_max_bar": None}, "needs an output limit"),
        ({"p_max_bar": -1.0}, "p_max_bar must be in"),
        ({"p_max_bar": 3.0, "pressure_margin_bar": 3.0}, "pressure_margin_bar must be below"),
        ({"dp_limit_bar": 0.0}, "dp_limit_bar must be in"),
    ],
)
def test_bad_feedback_config_names_the_field(kwargs: dict[str, float | None], needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        FeedbackConfig(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("setting", "needle"),
    [
        ("control.dp_limit_bar=-1", "control.dp_limit_bar"),
        ("control.dp_limit_bar=9", "control.dp_limit_bar"),
        ("control.pressure_margin_bar=2", "control.pressure_margin_bar"),
        (
            "control.pressure_margin_bar=0.9",
            "safety.max_pressure_bar − control.pressure_margin_bar",
        ),
    ],
)
def test_bad_limit_setting_is_a_clear_cli_error(tmp_path, setting: str, needle: str) -> None:
    over = ["--set", setting]
    if setting.endswith("0.9"):
        over += ["--set", "arm.pbar_range_bar=[1.0, 2.2]"]
    res = CliRunner().invoke(app, ["lissajous", "--out", str(tmp_path / "x"), *over])
    assert res.exit_code == 2, res.output
    assert needle in res.output and "Traceback" not in res.output
