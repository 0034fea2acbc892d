"""The arm description (``arm.*``): bellows angles, orientation, g, pressure units, consumers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm import pipeline
from softarm.allocation import BellowsGeometry, xi
from softarm.arm_spec import ORIENTATIONS, PRESSURE_UNITS, to_bar
from softarm.backends.fake import FakeCell
from softarm.config import ConfigError, config_to_dict
from softarm.control import trajectories as tr
from softarm.control.feedforward import static_hold_dp
from softarm.model.params import AxisParams
from softarm.simconfig import build_config, load_config
from softarm.tasks import track_experiment as te
from softarm.tasks.tracking import start_setpoints

TRUE = AxisParams(eta=8.0, T=0.003, d=0.135, k=9.4)


def test_defaults_are_the_paper() -> None:
    arm = load_config().arm
    assert arm.bellows_angles_deg == (0.0, 120.0, 240.0)
    assert arm.orientation == "upright" and arm.gravity_m_s2 == 9.81
    assert arm.pressure_unit == "bar" and arm.pbar_range_bar == (1.0, 1.2)


@pytest.mark.parametrize(
    ("unit", "values", "bar"),
    [
        ("kPa", [95, 120], (0.95, 1.2)),
        ("psi", [14.5038, 17.4045], (1.0, 1.2)),
        ("bar", [1, 2], (1, 2)),
    ],
)
def test_pressure_unit_applies_to_pbar_range(unit: str, values: list[float], bar: tuple) -> None:
    cfg = load_config(overrides=[f"arm.pressure_unit={unit}", f"arm.pbar_range={values}"])
    # psi values are rounded to 4 decimals: 1e-5 bar
    assert cfg.arm.pbar_range_bar == pytest.approx(bar, abs=1e-5)
    # input only: the saved configuration holds bar and reloads to the same tree
    saved = config_to_dict(cfg)["arm"]
    assert "pressure_unit" not in saved and "pbar_range" not in saved
    assert build_config(config_to_dict(cfg)).arm.pbar_range_bar == cfg.arm.pbar_range_bar


@settings(max_examples=50)
@given(st.sampled_from(sorted(PRESSURE_UNITS)), st.floats(0.0, 1000.0))
def test_to_bar_round_trip(unit: str, value: float) -> None:
    assert to_bar(value, unit) * PRESSURE_UNITS[unit] == pytest.approx(value, rel=1e-12)


def test_pressure_unit_errors() -> None:
    with pytest.raises(ConfigError, match="pressure_unit"):
        load_config(overrides=["arm.pressure_unit=atm", "arm.pbar_range=[1,2]"])
    with pytest.raises(ConfigError, match=r"or arm\.pbar_range_bar"):
        load_config(overrides=["arm.pbar_range=[1,1.2]", "arm.pbar_range_bar=[1,1.2]"])
    with pytest.raises(ConfigError, match="pbar_range_bar must satisfy"):
        load_config(overrides=["arm.pressure_unit=kPa", "arm.pbar_range=[120,95]"])


def test_geometry_and_orientation_errors() -> None:
    with pytest.raises(ConfigError, match=r"arm\.bellows_angles_deg.*degenerate"):
        load_config(overrides=["arm.bellows_angles_deg=[0,60,170]"])
    with pytest.raises(ConfigError, match=r"arm\.orientation.*unknown"):
        load_config(overrides=["arm.orientation=sideways"])
    with pytest.raises(ConfigError, match=r"arm\.orientation.*not all zero"):
        load_config(overrides=["arm.orientation=[0,0,0]"])
    assert load_config(overrides=["arm.orientation=[0,2,0]"]).arm.orientation == (0, 2, 0)


def test_feedback_config_follows_the_arm(model: object) -> None:
    cfg = load_config(overrides=["arm.orientation=hanging", "arm.bellows_angles_deg=[0,100,230]"])
    fb = te.feedback_config(cfg, model)  # type: ignore[arg-type]
    assert fb.gravity_dir == ORIENTATIONS["hanging"]
    assert fb.bellows == BellowsGeometry((0.0, 100.0, 230.0))
    default = te.feedback_config(load_config(), model)  # type: ignore[arg-type]
    assert default.gravity_dir == ORIENTATIONS["upright"] and default.bellows.is_paper


def test_start_setpoints_use_the_arm_geometry(model: object) -> None:
    """The setpoints that hold the first pose are ξ of the static hold with the stated
    placement and gravity: their torque per η, C p, is that hold."""
    cfg = load_config(overrides=["arm.orientation=lying", "arm.bellows_angles_deg=[0,100,230]"])
    fb = te.feedback_config(cfg, model)  # type: ignore[arg-type]
    traj = tr.hold(1.0, 10.0, 5.0, pbar_bar=1.1, mass_kg=0.2, dt_s=0.02)
    sp = start_setpoints(model, traj, fb)  # type: ignore[arg-type]
    hold = static_hold_dp(
        model,
        np.radians(10.0),
        np.radians(5.0),
        1.1,
        0.2,
        gravity_dir=fb.gravity_dir,  # type: ignore[arg-type]
    )
    np.testing.assert_allclose(fb.bellows.levers @ sp, hold, atol=1e-12)
    assert min(sp) == pytest.approx(1.1, abs=1e-12)
    # the paper's geometry would give other pressures
    assert not np.allclose(sp, np.array(xi(1.1, *hold), dtype=float).reshape(3))


@pytest.fixture(scope="module")
def model():  # type: ignore[no-untyped-def]
    """A model identified on the fake arm with g = 9.7 stated in the arm description."""
    cfg = load_config(
        overrides=[
            "experiments.identification.n_levels=2",
            "experiments.identification.holdout_pbar_bar=null",
            "experiments.identification.delay_s=0",
            "arm.gravity_m_s2=9.7",
        ]
    )
    return pipeline.identify(cfg, FakeCell(TRUE, TRUE, link_mass_kg=0.2, radius_m=0.3479)).value


def test_model_g_comes_from_the_arm(model) -> None:  # type: ignore[no-untyped-def]
    assert model.gravity_m_s2 == 9.7


def test_fake_arm_is_built_with_the_stated_placement() -> None:
    """``--backend fake`` builds its arm as ``arm.bellows_angles_deg`` states: setpoints ξ of
    that placement drive each axis with their Δp (C p), so the static angle is η Δp / k; the
    paper's ξ⁻¹ of the same setpoints would give other angles."""
    from softarm.backends.base import Command
    from softarm.backends.fake import fake_cell

    geo = BellowsGeometry((0.0, 100.0, 230.0))
    cfg = load_config(overrides=["arm.bellows_angles_deg=[0,100,230]"])
    backend = fake_cell(cfg).backend()
    assert backend.geometry == geo
    sp = np.array(xi(1.1, 0.3, -0.2, geo), dtype=float).reshape(3)
    meas = backend.reset(sp)
    want = (TRUE.eta * 0.3 / TRUE.k, TRUE.eta * -0.2 / TRUE.k)
    assert (meas.alpha_rad, meas.beta_rad) == pytest.approx(want, rel=1e-12)
    for _ in range(3):  # held: stays at that equilibrium
        meas = backend.step(Command(p_sp_bar=sp))
    assert (meas.alpha_rad, meas.beta_rad) == pytest.approx(want, rel=1e-9)
    paper = fake_cell(load_config()).backend().reset(sp)
    assert abs(paper.beta_rad - want[1]) > 0.1 * abs(want[1])


def test_constrained_update_refuses_another_placement() -> None:
    """The constrained update's bellows rows are the paper's ξ: another placement is refused
    (naming both keys), not limited through the paper's pressures."""
    with pytest.raises(ConfigError, match=r"learning\.constraints.*arm\.bellows_angles_deg"):
        load_config(overrides=["learning.constraints=true", "arm.bellows_angles_deg=[0,100,230]"])
    assert load_config(overrides=["learning.constraints=true"]).learning.constraints
    assert (
        load_config(overrides=["arm.bellows_angles_deg=[0,100,230]"]).learning.constraints is False
    )
