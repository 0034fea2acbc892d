"""Backends: the boundary at pressure setpoints and measurements (what real hardware offers)."""

from softarm.backends.base import Backend, Command, Measurement, Vacuum

__all__ = ["Backend", "Command", "Measurement", "Vacuum"]
