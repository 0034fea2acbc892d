"""Backends as plug-ins: resolve ``--backend NAME`` to a pipeline cell.

A backend is named by one of

* a built-in name: ``sim`` (the twin, the default), ``fake`` (the paper's linear model),
  ``net`` (a valve board on the UDP link, :mod:`softarm.backends.net`), ``serial`` (the same
  on a serial line, :mod:`softarm.backends.serial`) or ``mocap`` (the UDP board with the
  angles from a motion-capture system, :mod:`softarm.backends.mocap`);
* an entry point of the group ``softarm.backends`` (a third-party package declares
  ``[project.entry-points."softarm.backends"] myarm = "myarm.softarm:MyArm"``);
* ``module.path:Name`` (an importable module);
* ``path/to/file.py:Name`` (a file, loaded without installing it).

``Name`` is called as ``Name(config, seed=seed, **options)`` (``options`` from the ``backend``
config section or ``--backend-option key=value``). It returns either a *cell* (an object with
``backend``, ``reset``, ``observer`` and ``score``: :class:`softarm.pipeline.cell.Cell`) or a
*backend* (``clock``, ``reset``, ``step``, ``close``: :class:`softarm.backends.base.Backend`),
which :class:`BackendCell` turns into a cell. The contract is written in ``docs/backends.md``.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import inspect
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from numpy.typing import NDArray

from softarm.backends.base import Backend, Measurement

ENTRY_POINT_GROUP = "softarm.backends"
# Built-in backends, named like any plug-in (resolved on use, so this module depends on none).
BUILT_IN = {
    "sim": "softarm.sim.cell:TwinCell",
    "fake": "softarm.backends.fake:fake_cell",
    "net": "softarm.backends.net:net_cell",
    "serial": "softarm.backends.serial:serial_cell",
    "mocap": "softarm.backends.mocap:mocap_cell",
}


class BackendSpecError(ValueError):
    """A ``--backend`` value that names no usable backend (message names the value)."""


class BackendCell:
    """A cell around one user backend: the same arm serves every step.

    A real arm cannot mount a load or put an object on the tray by itself: the operator does it,
    so ``load_kg`` and ``with_object`` are passed on only to a backend whose factory accepts them
    (``backend_factory(load_kg=…, with_object=…)``). ``reset`` passes ``trial=`` when the
    backend's ``reset`` takes it. There are no ground-truth channels and no score.
    :meth:`close` closes every backend handed out (the command line calls it on every exit
    path).
    """

    kind = "backend"

    def __init__(self, make: Callable[..., Backend]) -> None:
        self._make = make
        params = inspect.signature(make).parameters
        self._takes_setup = "load_kg" in params or "with_object" in params
        self._current: Backend | None = None
        self.backends: list[Backend] = []

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> Backend:
        """The user's backend (a new one when the factory takes the load and object)."""
        if self._takes_setup:
            self.backends.append(self._make(load_kg=load_kg, with_object=with_object))
            return self.backends[-1]
        if self._current is None:
            self._current = self._make()
            self.backends.append(self._current)
        return self._current

    def close(self) -> None:
        """``close()`` every backend handed out (the contract asks it to be idempotent)."""
        for b in self.backends:
            b.close()

    def reset(
        self, backend: Backend, setpoints_bar: NDArray[Any], settle_s: float, trial: int
    ) -> Measurement:
        """``backend.reset(setpoints, settle_s[, trial=trial])``."""
        if "trial" in inspect.signature(backend.reset).parameters:
            return backend.reset(setpoints_bar, settle_s, trial=trial)  # type: ignore[call-arg]
        return backend.reset(setpoints_bar, settle_s)

    def observer(self, backend: Backend) -> None:
        """No ground truth on a user backend."""
        return None

    def score(self, backend: Backend) -> None:
        """Nobody judges a user backend's trials."""
        return None


def _load_attr(spec: str) -> Any:
    target, _, name = spec.rpartition(":")
    if not target or not name:
        raise BackendSpecError(
            f"--backend {spec!r}: expected one of {', '.join(BUILT_IN)}, an entry point of "
            f"{ENTRY_POINT_GROUP!r}, 'module.path:Name' or 'path/to/file.py:Name'"
        )
    if target.endswith(".py"):
        path = Path(target)
        if not path.is_file():
            raise BackendSpecError(f"--backend {spec!r}: file {path} does not exist")
        mod_spec = importlib.util.spec_from_file_location(f"softarm_plugin_{path.stem}", path)
        if mod_spec is None or mod_spec.loader is None:
            raise BackendSpecError(f"--backend {spec!r}: cannot load {path} as a module")
        module = importlib.util.module_from_spec(mod_spec)
        try:
            mod_spec.loader.exec_module(module)
        except Exception as exc:  # the user's file: report, never trace back
            raise BackendSpecError(f"--backend {spec!r}: loading {path} failed: {exc}") from None
    else:
        try:
            module = importlib.import_module(target)
        except ImportError as exc:
            raise BackendSpecError(f"--backend {spec!r}: cannot import {target}: {exc}") from None
    if not hasattr(module, name):
        raise BackendSpecError(f"--backend {spec!r}: {target} has no attribute {name!r}")
    return getattr(module, name)


def _entry_point(name: str) -> Any | None:
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            try:
                return ep.load()
            except Exception as exc:
                raise BackendSpecError(f"--backend {name!r}: entry point failed: {exc}") from None
    return None


def resolve(spec: str) -> Any:
    """The factory named by ``spec`` (entry point, ``module:Name`` or ``file.py:Name``)."""
    found = _entry_point(spec) if ":" not in spec else None
    return found if found is not None else _load_attr(spec)


def make_cell(spec: str, cfg: Any, seed: int = 0, options: Mapping[str, Any] | None = None) -> Any:
    """The pipeline cell for ``--backend spec``.

    Raises
    ------
    BackendSpecError
        ``spec`` names nothing usable, or the factory's result is neither a cell nor a backend.
    """
    opts = dict(options or {})
    factory = resolve(BUILT_IN.get(spec, spec))
    try:
        made = factory(cfg, seed=seed, **opts)
    except (TypeError, ValueError) as exc:
        raise BackendSpecError(f"--backend {spec}: calling it failed: {exc}") from None
    if all(hasattr(made, a) for a in ("backend", "reset", "observer", "score")):
        return made
    if all(hasattr(made, a) for a in ("reset", "step", "close", "clock")):
        return BackendCell(lambda: made)
    raise BackendSpecError(
        f"--backend {spec!r}: {type(made).__name__} is neither a cell (backend, reset, observer, "
        "score) nor a backend (clock, reset, step, close); see docs/backends.md"
    )
