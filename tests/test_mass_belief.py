"""The stack is told the object's prior range at most: the true mass stays in the twin."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from softarm.simconfig import load_config
from softarm.tasks import cycle as cy

PRIOR = "pick_and_place.object_mass_prior_kg=[0.05,0.35]"


def _numbers(tree: Any) -> list[float]:
    """Every number in a nested dump."""
    if isinstance(tree, dict):
        return [v for x in tree.values() for v in _numbers(x)]
    if isinstance(tree, (list, tuple)):
        return [v for x in tree for v in _numbers(x)]
    return [float(tree)] if isinstance(tree, (int, float)) and not isinstance(tree, bool) else []


@pytest.mark.parametrize(
    "truth", ["twin.scene.object_mass_kg=0.3137", "twin.scene.object_mass_range_kg=[0.0713,0.3391]"]
)
def test_controller_config_carries_no_true_mass(truth: str) -> None:
    sim = load_config(overrides=[truth, PRIOR])
    stack = sim.stack()
    dump = stack.model_dump()
    assert "twin" not in dump
    for v in (0.3137, 0.0713, 0.3391):  # the truth's numbers appear nowhere in the stack
        assert all(abs(x - v) > 1e-9 for x in _numbers(dump))
    # the stack's config and the mass its plan assumes do not depend on the truth
    other = load_config(overrides=["twin.scene.object_mass_kg=0.07", PRIOR]).stack()
    assert other.model_dump() == dump
    assert cy.object_mass_kg(stack) == pytest.approx(0.2)  # the prior's centre
    assert cy.mass_unknown(stack)
    # the check sees a number where there is one: the simulation config holds the truth
    assert any(
        abs(x - 0.3137) < 1e-12 or abs(x - 0.0713) < 1e-12 for x in _numbers(sim.model_dump())
    )


def test_seal_transient_is_masked_from_the_learning() -> None:
    from softarm.tasks.pick_and_place import _masked

    m = np.ones(10, dtype=bool)
    out = _masked(m, 4, 7)  # samples 4..6 = lifted outputs 3..5
    assert out.tolist() == [True] * 3 + [False] * 3 + [True] * 4
    assert m.all()  # the given mask is not changed
