"""Shared fixtures: a deterministic twin configuration for tests."""

from __future__ import annotations

import pytest

from softarm.simconfig import SimConfig, load_config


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
