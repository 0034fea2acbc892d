"""The simulated arm (digital twin): physics richer than the controller's model.

Only :mod:`softarm.sim.backend` and tests use this package; the control stack never imports it.

The compiled kernels are cached on disk by numba. numba invalidates a cached function only when
its own source file changes, not when a function it calls (in another module) does, so the cache
directory is keyed by a hash of all kernel sources: editing any of them recompiles everything.
``NUMBA_CACHE_DIR``, when set, is respected as is.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def _configure_kernel_cache() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    import numba

    here = Path(__file__).resolve().parent
    sources = [*sorted(here.glob("*.py")), here.parent / "control" / "pressure_pid.py"]
    digest = hashlib.sha256()
    for src in sources:
        digest.update(src.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    target = base / "softarm" / f"numba-{digest.hexdigest()[:16]}"
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    numba.config.CACHE_DIR = str(target)  # type: ignore[attr-defined]


_configure_kernel_cache()
