"""Shared fixtures: a deterministic twin configuration for tests."""

from __future__ import annotations

import pytest
from hypothesis import settings

from softarm.simconfig import SimConfig, load_config

# Hypothesis's 200 ms per-example deadline measures the machine, not the code: `make test` runs
# two test workers on two cores, where a slow example would become a Flaky error. Off for every
# property test (those that state their own settings already set deadline=None).
settings.register_profile("softarm", deadline=None)
settings.load_profile("softarm")


def quiet_overrides() -> list[str]:
    """Overrides that switch off every random effect (noise, dropouts, disturbances)."""
    return [
        "twin.disturbances.enabled=false",
        "twin.effects.sensor_noise=false",
        "twin.effects.mocap_noise=false",
        "twin.effects.mocap_dropouts=false",
    ]


@pytest.fixture
def cfg() -> SimConfig:
    """The default configuration (full twin, all effects)."""
    return load_config()


@pytest.fixture
def quiet_cfg() -> SimConfig:
    """The full twin without any random effect."""
    return load_config(overrides=quiet_overrides())
