"""softarm: control stack of a spherical soft robotic arm."""

__version__ = "0.1.0"
