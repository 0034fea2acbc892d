"""The twin's Measurement, built without the frozen dataclass's __init__, is the same object."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from softarm.backends.base import Command, Measurement
from softarm.sim.backend import SimBackend
from softarm.simconfig import SimConfig
from softarm.twin import layout as Ly


def _reference(m: np.ndarray, b: SimBackend) -> Measurement:
    """The measurement vector through the dataclass's own constructor."""
    return Measurement(
        tick=int(m[Ly.M_TICK]),
        time_s=b.clock.tick_time(int(m[Ly.M_TICK])),
        frame=int(m[Ly.M_FRAME]),
        capture_time_s=b.clock.tick_time(int(m[Ly.M_CAPTURE_TICK])),
        alpha_rad=float(m[Ly.M_ALPHA]),
        beta_rad=float(m[Ly.M_BETA]),
        valid=bool(m[Ly.M_VALID]),
        p_bar=m[Ly.M_P : Ly.M_P + 3].copy(),
        vacuum_bar=float(m[Ly.M_PVAC]),
        tripped=bool(m[Ly.M_TRIPPED]),
        saturated_ticks=int(m[Ly.M_SAT]),
        valve_command=m[Ly.M_U : Ly.M_U + 3].copy(),
        radius_m=float(m[Ly.M_RADIUS]),
    )


def test_measurement_equals_the_constructors(cfg: SimConfig) -> None:
    b = SimBackend(cfg, seed=3)
    b.reset(np.array([1.0, 1.2, 0.9]), settle_s=0.2)
    for _ in range(12):
        got = b.step(Command(np.array([1.4, 0.8, 1.1])))
        ref = _reference(b._meas, b)
        assert set(vars(got)) == {f.name for f in dataclasses.fields(Measurement)}
        for f in dataclasses.fields(Measurement):
            a, r = getattr(got, f.name), getattr(ref, f.name)
            assert type(a) is type(r), f.name
            if isinstance(r, np.ndarray):
                np.testing.assert_array_equal(a, r)
                assert a.flags.owndata  # a private copy, not a view of the twin's buffer
            elif isinstance(r, float) and math.isnan(r):
                assert math.isnan(a), f.name
            else:
                assert a == r, f.name
    assert got.link_ok and got.valid
    assert abs(got.radius_m - b.truth.radius_m) < 1e-3  # the capture's R, 0.1 mm noise
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.tick = 0  # type: ignore[misc]
    moved = dataclasses.replace(got, tick=got.tick + 1)
    assert moved.tick == got.tick + 1 and moved.frame == got.frame
