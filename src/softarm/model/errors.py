"""Errors of model files (kept apart so that the model and its checks import them both)."""

from __future__ import annotations


class ModelFileError(ValueError):
    """A model file is missing, malformed or inconsistent; the message names the field."""
