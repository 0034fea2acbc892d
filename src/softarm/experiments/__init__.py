"""Experiments that run on any backend through the 50 Hz runner."""
