"""The simulation's file-level configuration: the stack's sections plus the twin's ``twin:``.

Simulation-side (the twin, its backends, the simulated cell and the commands that build them):
one configuration file holds both trees, so existing files and ``--set twin.x=…`` keep working.
The stack never receives a :class:`SimConfig`: it gets :meth:`SimConfig.stack`, a plain
:class:`~softarm.config.StackConfig` without the twin's true parameters.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Self

from pydantic import model_validator

from softarm.config import StackConfig, StackSections, load_config_as, validate_config
from softarm.twin.params import TwinParams


class SimConfig(StackSections):
    """The whole file: the stack's sections and the simulated arm's parameters (``twin``)."""

    twin: TwinParams = TwinParams()

    @model_validator(mode="after")
    def _mocap_divides(self) -> Self:
        mocap_rate = self.twin.mocap.rate_hz
        if self.timing.inner_rate_hz % mocap_rate:
            raise ValueError(
                f"twin.mocap.rate_hz={mocap_rate} must divide "
                f"timing.inner_rate_hz={self.timing.inner_rate_hz}"
            )
        return self

    def stack(self) -> StackConfig:
        """The stack's configuration: every section but ``twin`` (validated again, frozen)."""
        return StackConfig.model_validate(self.model_dump(exclude={"twin"}))


def build_config(data: dict[str, Any]) -> SimConfig:
    """Validate a config dict (stack sections and ``twin``) into a frozen :class:`SimConfig`."""
    return validate_config(SimConfig, data)


def load_config(path: Path | None = None, overrides: list[str] | None = None) -> SimConfig:
    """Load the config file (optional), apply ``--set`` overrides, validate strictly."""
    return load_config_as(SimConfig, path, overrides)
