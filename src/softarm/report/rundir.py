"""Read a pick-and-place run directory for the report, tolerating missing or broken parts.

Nothing here simulates: every value comes from files a run already wrote. A part that is
absent, unreadable or lacks a key reads as ``None`` and the report shows it as "not in this
run".
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from softarm import store
from softarm.results import load_signals
from softarm.runner import RunLog

NOT_IN_RUN = "not in this run"

SUBDIRS = (
    "lissajous",
    "identify",
    "track",
    "learn_carry",
    "learn_return",
    "learn_pick",
    "joint",
    "trials",
)


def load_paper_figures() -> dict[str, Any]:
    """The paper's headline figures shipped as package data (``softarm/data``).

    Returns
    -------
    dict
        The parsed ``paper_figures.json`` (values with the section of the paper they come from).
    """
    text = resources.files("softarm.data").joinpath("paper_figures.json").read_text("utf-8")
    data: dict[str, Any] = json.loads(text)
    return data


def read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object from ``path``, or ``None`` if the file is missing or not a JSON object."""
    return store.read_json_object(Path(path))


def read_yaml(path: Path) -> dict[str, Any] | None:
    """A YAML mapping from ``path``, or ``None`` if missing or not a mapping."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return None
    return data if isinstance(data, dict) else None


def read_jsonl(path: Path) -> list[dict[str, Any]] | None:
    """The complete records of ``path`` (a torn last line is skipped), or ``None``.

    The run store's torn-line policy (:func:`softarm.store.read_jsonl`); a file that is
    missing, unreadable or has a corrupt complete line reads as ``None`` ("not in this run").
    """
    try:
        return store.read_jsonl(Path(path)) if Path(path).is_file() else None
    except (OSError, store.StorageError):
        return None


def dig(data: Any, *keys: str | int) -> Any:
    """``data[k0][k1]...`` or ``None`` as soon as a level is missing or of the wrong type."""
    for k in keys:
        if isinstance(k, int):
            if not isinstance(data, list) or not -len(data) <= k < len(data):
                return None
            data = data[k]
        else:
            if not isinstance(data, dict) or k not in data:
                return None
            data = data[k]
    return data


def number(value: Any) -> float | None:
    """``value`` as a finite float, or ``None`` (booleans, strings, NaN and inf are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    v = float(value)
    return v if v == v and abs(v) != float("inf") else None


@dataclass
class RunData:
    """Everything the report needs from one run directory (``None`` = not in this run).

    Attributes
    ----------
    root : Path
        The run directory.
    metrics : dict or None
        Top-level ``metrics.json`` (pick-and-place).
    config : dict or None
        Top-level ``config.yaml`` (falls back to the first sub-run's config for the scene).
    provenance : dict or None
        Top-level ``provenance.json``.
    marker : dict or None
        The run store's marker (``None`` for a directory written before markers, or not a run).
    parts : dict
        ``metrics.json`` of each sub-directory in :data:`SUBDIRS` (``None`` where absent).
    trials : list or None
        Records of ``trials/manifest.jsonl``.
    """

    root: Path
    metrics: dict[str, Any] | None = None
    config: dict[str, Any] | None = None
    provenance: dict[str, Any] | None = None
    marker: dict[str, Any] | None = None
    parts: dict[str, dict[str, Any] | None] = field(default_factory=dict)
    trials: list[dict[str, Any]] | None = None

    def part(self, name: str) -> dict[str, Any] | None:
        """The metrics of sub-run ``name`` (``None`` if not in this run)."""
        return self.parts.get(name)

    def figure(self, rel: str) -> Path | None:
        """The path of figure ``rel`` (relative to the run directory) if the file exists."""
        path = self.root / rel
        return path if path.is_file() and path.stat().st_size > 0 else None

    def final_cycle(self, name: str = "final_cycle.h5") -> RunLog | None:
        """The saved signals ``joint/<name>`` (see :func:`softarm.results.load_signals`)."""
        path = self.root / "joint" / name
        if not path.is_file():
            return None
        try:
            return load_signals(path)
        except (OSError, KeyError, ValueError):
            return None

    def final_cycle_radius_m(self) -> tuple[float, float] | None:
        """Smallest and largest arm radius (truth) over the final cycle, if saved."""
        log = self.final_cycle()
        r = None if log is None else log.truth.get("radius_m")
        if r is None or not np.isfinite(r).any():
            return None
        return float(np.nanmin(r)), float(np.nanmax(r))

    def scene(self) -> dict[str, Any] | None:
        """The ``twin.scene`` section of the run's configuration, if recorded."""
        scene = dig(self.config, "twin", "scene")
        return scene if isinstance(scene, dict) else None


def load_run(root: Path) -> RunData:
    """Read a run directory; missing files give ``None`` fields, never an exception.

    Parameters
    ----------
    root : Path
        The run directory (need not contain every part).

    Returns
    -------
    RunData
    """
    root = Path(root)
    parts = {name: read_json(root / name / "metrics.json") for name in SUBDIRS}
    config = read_yaml(root / "config.yaml")
    if dig(config, "twin", "scene") is None:
        for name in ("joint", *SUBDIRS):
            sub = read_yaml(root / name / "config.yaml")
            if dig(sub, "twin", "scene") is not None:
                config = sub
                break
    return RunData(
        root=root,
        metrics=read_json(root / "metrics.json"),
        config=config,
        provenance=read_json(root / "provenance.json"),
        marker=store.read_marker(root),
        parts=parts,
        trials=read_jsonl(root / "trials" / "manifest.jsonl"),
    )
