"""The joint learning takes the largest seal factor whose certificate converges."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from softarm.simconfig import load_config
from softarm.tasks import pick_and_place_run as ppr


def _fake(monkeypatch: pytest.MonkeyPatch, converging: set[float]) -> list[float]:
    tried: list[float] = []

    def weight(cycle: Any, w_e: float, factor: float) -> np.ndarray:
        tried.append(factor)
        return np.full(3, w_e * factor)

    def problem(*args: Any, **kw: Any) -> Any:
        return SimpleNamespace(summary={"converges": tried[-1] in converging})

    monkeypatch.setattr(ppr, "joint_error_weight", weight)
    monkeypatch.setattr(ppr.lt, "ilc_problem", problem)
    return tried


@pytest.mark.parametrize(
    ("converging", "tried", "used"),
    [
        ({10.0, 5.0, 1.0}, [10.0], 10.0),  # the default: the configured factor, nothing else
        ({2.5, 1.25, 1.0}, [10.0, 5.0, 2.5], 2.5),
        ({1.0}, [10.0, 5.0, 2.5, 1.25, 1.0], 1.0),
        (set(), [10.0, 5.0, 2.5, 1.25, 1.0], 10.0),  # none: the configured one (refused later)
    ],
)
def test_seal_factor_is_halved_until_the_certificate_converges(
    monkeypatch: pytest.MonkeyPatch, converging: set[float], tried: list[float], used: float
) -> None:
    seen = _fake(monkeypatch, converging)
    cfg = load_config().stack()
    cycle = SimpleNamespace(trajectory=None)
    p = ppr._joint_problem(cfg, None, None, cycle)  # type: ignore[arg-type]
    assert seen == tried
    assert p.summary["seal_weight"] == used
    assert p.summary["converges"] == bool(converging)
