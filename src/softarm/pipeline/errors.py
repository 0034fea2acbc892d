"""The two kinds of failure a pipeline step reports (the CLI maps them to exit codes)."""

from __future__ import annotations


class UserError(Exception):
    """Bad input (config, option value, data file, model, run directory): exit code 2."""


class RunFailedError(Exception):
    """The run itself failed (unsafe command, backend fault, aborted learning): exit code 3."""
