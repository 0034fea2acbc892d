"""Start ``softarm sim-server`` in a subprocess for a benchmark (shared by the link benchmarks)."""

from __future__ import annotations

import os
import subprocess
import sys


def start(*args: str) -> tuple[subprocess.Popen[str], str]:
    """``softarm sim-server ARGS…`` started and ready; (process, where it listens).

    Raises
    ------
    RuntimeError
        If the server's first line is not its ``listening on WHERE`` line.
    """
    cmd = [sys.executable, "-m", "softarm.cli", "sim-server", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=os.environ)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if "listening on " not in line:
        proc.kill()
        raise RuntimeError(f"sim-server did not start: {line!r}")
    return proc, line.split("listening on ")[1].split()[0]
