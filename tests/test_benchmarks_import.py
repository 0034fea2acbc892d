"""Every benchmark script stays importable against the current package.

The benchmarks are run by hand (their figures are committed JSON, never timed tests), so an API
change that breaks one would otherwise go unnoticed until someone re-measures. Each script is
imported in a fresh interpreter (some set BLAS thread variables at import) without running its
``main``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p.stem for p in BENCH.glob("*.py"))


def test_there_are_benchmarks() -> None:
    assert len(SCRIPTS) >= 5, SCRIPTS


@pytest.mark.parametrize("name", SCRIPTS)
def test_benchmark_imports(name: str) -> None:
    code = f"import sys; sys.path.insert(0, {str(BENCH)!r}); import {name}"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
