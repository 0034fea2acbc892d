"""Run directories: atomic files, the resolved config, metrics, signals (HDF5), manifest.

Layout of a run directory::

    run/
      config.yaml        resolved configuration (every parameter actually used)
      provenance.json    seed, command, package versions, code version
      metrics.json       headline figures of the run
      signals.h5         logged signals (see :func:`save_signals`)
      signals.mcap       the same signals for Foxglove, with ``--mcap`` (:mod:`softarm.logs_mcap`)
      figures/*.png      figures
      manifest.jsonl     append-only record of completed steps (a line counts once complete)

Every file goes through the run store (:mod:`softarm.store`): written to a temporary name,
flushed, fsynced and renamed, so a crash leaves either the old or the new file, never half of
one, and recorded in the run's ledger. An existing run directory is never overwritten unless
``force`` is given, and then only the files softarm wrote are deleted.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from softarm import __version__, logs_mcap
from softarm.runner import RunLog
from softarm.store import (
    RunDirError,
    append_jsonl,
    atomic_path,
    atomic_write_bytes,
    open_run,
    read_jsonl,
    store_of,
    write_json,
    yaml_bytes,
)
from softarm.store import jsonable as _jsonable

__all__ = [
    "RunDirError",
    "append_manifest",
    "atomic_write_bytes",
    "load_signals",
    "prepare_run_dir",
    "provenance",
    "read_manifest",
    "save_signals",
    "write_config",
    "write_json",
]


def prepare_run_dir(out: Path, force: bool = False, resume: bool = False) -> Path:
    """Open ``out`` as a run (see :func:`softarm.store.open_run`) and return its directory.

    Kept for callers that want a path: the store stays open (locked, recording what is
    written) until the command ends (:func:`softarm.cli_common.guarded` closes it). Inside a
    run already open in this process it opens a sub-run. ``force`` deletes only what softarm
    wrote; ``resume`` requires an existing run.
    """
    return open_run(out, force=force, resume=resume).dir


def write_config(path: Path, config: dict[str, Any]) -> None:
    """Atomic YAML file of the resolved configuration.

    In a resumed run ``config.yaml`` is never rewritten (see :meth:`RunStore.write_yaml`).
    """
    path = Path(path)
    st = store_of(path)
    if st is not None and path.parent == st.dir:
        st.write_yaml(path.name, config)
        return
    atomic_write_bytes(path, yaml_bytes(config))


def append_manifest(path: Path, record: dict[str, Any]) -> None:
    """Append one complete JSON line to the manifest and fsync it (torn tail repaired first)."""
    append_jsonl(path, json.dumps(_jsonable(record)).encode("utf-8"))


def read_manifest(path: Path) -> list[dict[str, Any]]:
    """Complete lines of the manifest (see :func:`softarm.store.read_jsonl`)."""
    return read_jsonl(path)


def _git_revision() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        res = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        return res.stdout.strip() or None if res.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(seed: int, command: list[str] | None = None) -> dict[str, Any]:
    """Seed, command line, versions of softarm and its main dependencies, code revision."""
    import numba
    import scipy

    import control

    return {
        "softarm": __version__,
        "git_revision": _git_revision(),
        "seed": seed,
        "command": command if command is not None else sys.argv,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "control": control.__version__,
        "numba": numba.__version__,
        "h5py": h5py.__version__,
    }


UNITS = {
    "alpha_rad": "rad",
    "beta_rad": "rad",
    "tip_alpha_rad": "rad",
    "tip_beta_rad": "rad",
    "p_bar": "bar gauge",
    "p_sp_bar": "bar gauge",
    "vacuum_bar": "bar gauge",
    "radius_m": "m",
    "capture_time_s": "s",
    "load_kg": "kg",
}


def save_signals(path: Path, log: RunLog, attrs: dict[str, Any] | None = None) -> None:
    """Store a :class:`RunLog` as HDF5: datasets ``time_s`` and ``<group>/<name>``.

    Groups: ``measured`` (what the stack saw), ``command`` (what it sent), ``info`` (policy
    values such as references), ``truth`` (the twin's ground truth; absent on hardware). Each
    dataset has a ``unit`` attribute where known (names also end in their unit).

    In a run opened with ``--mcap`` (:func:`softarm.logs_mcap.enable`) the same signals are
    also written as ``<stem>.mcap`` beside the file (:func:`softarm.logs_mcap.write_mcap`).
    """
    with atomic_path(Path(path)) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = "softarm.signals"
        f.attrs["version"] = 1
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
        f.create_dataset("time_s", data=log.time_s).attrs["unit"] = "s"
        for group, data in (
            ("measured", log.measured),
            ("command", log.command),
            ("info", log.info),
            ("truth", log.truth),
        ):
            g = f.create_group(group)
            for name, arr in data.items():
                ds = g.create_dataset(name, data=arr, compression="gzip", compression_opts=4)
                if name in UNITS:
                    ds.attrs["unit"] = UNITS[name]
    if logs_mcap.wanted(Path(path)):
        logs_mcap.write_mcap(Path(path).with_suffix(".mcap"), log, attrs)


def load_signals(path: Path) -> RunLog:
    """Read a signals file written by :func:`save_signals`."""
    with h5py.File(path, "r") as f:
        groups: dict[str, dict[str, np.ndarray]] = {}
        for group in ("measured", "command", "info", "truth"):
            groups[group] = {k: f[group][k][()] for k in f[group]} if group in f else {}
        return RunLog(
            time_s=f["time_s"][()],
            measured=groups["measured"],
            command=groups["command"],
            info=groups["info"],
            truth=groups["truth"],
        )
