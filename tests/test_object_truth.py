"""The twin's object (truth) is configured in ``twin.scene`` only; the stack's belief never
changes it; per-trial masses are drawn from the seeded trial draw; the eject schedule."""

from __future__ import annotations

import math

import pytest

from softarm.sim.cell import cell_config
from softarm.simconfig import load_config
from softarm.tasks.cycle import mass_unknown, object_mass_kg
from softarm.tasks.eject_schedule import EjectModel, eject_offset, landing_offset
from softarm.twin.disturbances import draw


def test_belief_does_not_overwrite_the_truth() -> None:
    sim = load_config(overrides=["pick_and_place.object_mass_kg=0.1"])
    assert cell_config(sim).twin.scene.object_mass_kg == pytest.approx(0.2)
    assert object_mass_kg(sim.stack()) == pytest.approx(0.1)


def test_prior_is_the_belief_and_excludes_a_known_mass() -> None:
    sim = load_config(overrides=["pick_and_place.object_mass_prior_kg=[0.05,0.35]"])
    assert mass_unknown(sim.stack()) and object_mass_kg(sim.stack()) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="exclusive"):
        load_config(
            overrides=[
                "pick_and_place.object_mass_prior_kg=[0.05,0.35]",
                "pick_and_place.object_mass_kg=0.1",
            ]
        )


def test_per_trial_mass_is_drawn_reproducibly_and_leaves_other_draws_alone() -> None:
    fixed = load_config().twin
    ranged = load_config(overrides=["twin.scene.object_mass_range_kg=[0.05,0.35]"]).twin
    ms = [draw(ranged, 0, j).object_mass_kg for j in range(200)]
    assert all(0.05 <= m <= 0.35 for m in ms)  # type: ignore[operator]
    assert ms == [draw(ranged, 0, j).object_mass_kg for j in range(200)]
    assert min(ms) < 0.08 and max(ms) > 0.32  # type: ignore[type-var]  # covers the range
    a, b = draw(fixed, 0, 5), draw(ranged, 0, 5)
    assert (a.eject_factor, a.load_mass_factor) == (b.eject_factor, b.load_mass_factor)
    assert a.object_mass_kg == pytest.approx(0.2)


def test_object_types_are_drawn_from_the_list() -> None:
    twin = load_config(
        overrides=[
            'twin.scene.object_types=[{"name": "foam", "mass_kg": 0.05}, '
            '{"name": "steel", "mass_kg": 0.35}]'
        ]
    ).twin
    names = {draw(twin, 1, j).object_name for j in range(40)}
    assert names == {"foam", "steel"}


EM = EjectModel(0.02, 0.25, 0.08, 0.01, 4.0, 0.3479, 9.81, 30.0, 0.0)


@pytest.mark.parametrize("mass", [0.2, 0.35])
def test_eject_schedule_keeps_the_nominal_pose_for_heavy_objects(mass: float) -> None:
    # the paper's 0.2 kg object keeps the paper's release pose (its worst predicted landing,
    # 15.3 mm, is within the 20 mm target)
    assert eject_offset(EM, mass) == (0.0, 0.0)


@pytest.mark.parametrize("mass", [0.05, 0.1, 0.15])
def test_eject_schedule_brings_a_light_object_into_the_opening(mass: float) -> None:
    # inside the opening (30 mm allowance per coordinate) at the impulse ±1.5σ
    da, db = eject_offset(EM, mass)
    assert (da, db) != (0.0, 0.0)
    assert db <= 0 and abs(math.degrees(db)) <= 8.3  # the clearance bound asin(0.05/0.3479)
    for f in (0.625, 1.0, 1.375):
        y, z = landing_offset(EM, mass, da, db, 0.02 * f)
        assert max(abs(y), abs(z)) <= 0.03
    y0, z0 = landing_offset(EM, mass, 0.0, 0.0, 0.02 * 1.375)
    assert max(abs(y0), abs(z0)) > max(abs(y), abs(z))
