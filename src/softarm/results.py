"""Run directories: atomic files, the resolved config, metrics, signals (HDF5), manifest.

Layout of a run directory::

    run/
      config.yaml        resolved configuration (every parameter actually used)
      provenance.json    seed, command, package versions, code version
      metrics.json       headline figures of the run
      signals.h5         logged signals (see :func:`save_signals`)
      figures/*.png      figures
      manifest.jsonl     append-only record of completed steps (a line counts once complete)

Every file is written to a temporary name, flushed, fsynced and renamed, so a crash leaves
either the old or the new file, never half of one. An existing run directory is never
overwritten unless ``force`` is given.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import yaml

from softarm import __version__
from softarm.runner import RunLog


class RunDirError(RuntimeError):
    """The run directory cannot be used (exists without --force, not writable…)."""


def prepare_run_dir(out: Path, force: bool = False, resume: bool = False) -> Path:
    """Create ``out``; refuse an existing non-empty directory unless ``force`` or ``resume``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"--out {out}: exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not resume:
        if not force:
            raise RunDirError(
                f"--out {out}: directory exists and is not empty; use --force to overwrite"
            )
        shutil.rmtree(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    return out


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same directory, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path: Path, data: Any) -> None:
    """Atomic JSON file (NaN/inf stored as null)."""
    text = json.dumps(_jsonable(data), indent=2, sort_keys=False) + "\n"
    atomic_write_bytes(path, text.encode("utf-8"))


def write_config(path: Path, config: dict[str, Any]) -> None:
    """Atomic YAML file of the resolved configuration."""
    atomic_write_bytes(path, yaml.safe_dump(config, sort_keys=False).encode("utf-8"))


def append_manifest(path: Path, record: dict[str, Any]) -> None:
    """Append one complete JSON line to the manifest and fsync it."""
    line = json.dumps(_jsonable(record)) + "\n"
    with open(path, "a", encoding="utf-8") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


def read_manifest(path: Path) -> list[dict[str, Any]]:
    """Complete lines of the manifest (a torn last line is ignored)."""
    if not Path(path).exists():
        return []
    out = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out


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
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with h5py.File(tmp, "w") as f:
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
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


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
