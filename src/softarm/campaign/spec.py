"""Campaign specification: variants, studies, seeds, and their expansion into cells.

A spec (YAML) names arm *variants* (dotted config overrides, a value ``{scale: f}`` multiplying
the base configuration's value), and *studies*; each study crosses its variants with its seeds
(a grid) or draws ``sample.n`` variants uniformly from ``sample.ranges`` (a random sample), and
each pair is one *cell*:

* ``kind: pipeline``: the whole pick-and-place pipeline (:func:`softarm.pipeline.pick_and_place`)
  on the variant;
* ``kind: trials``: ``trials`` consecutive cycles with the learnt correction and the model of an
  existing pick-and-place run (``from_run: DIR``, relative to the spec's folder) or of a
  pipeline cell of the same campaign (``from_cell: study/variant/seedK``), on the variant: does
  the learnt cycle survive this arm change?
* ``kind: learn``: the joint learning started from that learnt state (its model, its correction
  resampled onto the variant's cycle; no identification, no phases learnt alone), then the
  trials: how much learning recovers the change?

Seeds are deterministic per cell: seed index ``k`` is the ``k``-th child of
``numpy.random.SeedSequence(spec.seed).spawn``, the same in every study and variant (common
random numbers: variants are compared on the same disturbance draws).

Example::

    name: robustness
    seed: 14
    seeds: 5
    variants:
      nominal: {}
      stiffness-30:
        twin.joint.stiffness_base_nm_rad: {scale: 0.7}
    studies:
      - {name: source, kind: pipeline, variants: [nominal], seeds: [0], trials: 30}
      - {name: trials, kind: trials, from_cell: source/nominal/seed0, trials: 30}
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from softarm.config import ConfigError

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")
CELL_ID = re.compile(r"^[^/]+/[^/]+/seed\d+$")


class SpecError(ValueError):
    """The campaign spec is invalid; the message names the field."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Scale(_Frozen):
    """A value relative to the base configuration's: ``base × scale``."""

    scale: float = Field(gt=0, le=100)


Value = Scale | bool | int | float | str | list[Any]


class Sample(_Frozen):
    """A random sample of ``n`` variants, each key drawn uniformly from its [low, high]."""

    n: int = Field(ge=1, le=10_000)
    ranges: dict[str, tuple[float, float]]

    @model_validator(mode="after")
    def _ordered(self) -> Sample:
        for key, (lo, hi) in self.ranges.items():
            if not lo <= hi:
                raise ValueError(f"sample.ranges.{key}: low {lo} > high {hi}")
        return self


class Study(_Frozen):
    """One study: a kind of cell over variants × seeds (or a random sample × seeds)."""

    name: str
    kind: Literal["pipeline", "trials", "learn"]
    variants: list[str] | Literal["all"] = "all"
    sample: Sample | None = None
    seeds: list[int] | None = Field(None, description="seed indices (default: all the spec's)")
    trials: int = Field(30, ge=1, le=100_000)
    iterations: int | None = Field(None, ge=0, le=500, description="joint iterations (pipeline)")
    set: list[str] = Field(default_factory=list, description="overrides of this study's cells")
    from_run: str | None = None
    from_cell: str | None = None

    @model_validator(mode="after")
    def _source(self) -> Study:
        if not NAME.match(self.name):
            raise ValueError(f"study name {self.name!r}: letters, digits, _ . + - only")
        has = (self.from_run is not None) + (self.from_cell is not None)
        if self.kind != "pipeline" and has != 1:
            raise ValueError(f"study {self.name}: kind {self.kind} needs from_run or from_cell")
        if self.kind == "pipeline" and has:
            raise ValueError(f"study {self.name}: kind pipeline takes no from_run/from_cell")
        if self.from_cell is not None and not CELL_ID.match(self.from_cell):
            raise ValueError(f"study {self.name}: from_cell must be study/variant/seedK")
        if self.sample is not None and self.variants != "all":
            raise ValueError(f"study {self.name}: give variants or sample, not both")
        return self


def _nominal() -> dict[str, dict[str, Value]]:
    return {"nominal": {}}


class CampaignSpec(_Frozen):
    """The whole campaign file."""

    name: str
    seed: int = Field(0, ge=0)
    seeds: int = Field(1, ge=1, le=1000, description="number of seed indices")
    config: str | None = Field(None, description="base config file, relative to the spec")
    set: list[str] = Field(default_factory=list, description="overrides of every cell")
    variants: dict[str, dict[str, Value]] = Field(default_factory=lambda: _nominal())
    studies: list[Study]

    @model_validator(mode="after")
    def _names(self) -> CampaignSpec:
        for v in self.variants:
            if not NAME.match(v):
                raise ValueError(f"variant name {v!r}: letters, digits, _ . + - only")
        names = [s.name for s in self.studies]
        if len(set(names)) != len(names):
            raise ValueError("study names must be unique")
        for s in self.studies:
            for v in [] if s.variants == "all" else s.variants:
                if v not in self.variants:
                    raise ValueError(f"study {s.name}: unknown variant {v!r}")
            if s.seeds is not None and any(not 0 <= k < self.seeds for k in s.seeds):
                raise ValueError(f"study {s.name}: seed indices must be in [0, {self.seeds})")
        return self


@dataclass(frozen=True)
class CellSpec:
    """One cell of a campaign, fully resolved (what a worker needs to run it).

    Attributes
    ----------
    id : str
        ``study/variant/seedK``, also its directory below ``DIR/cells``.
    overrides : list of str
        Every ``key=value`` override of the cell, spec-wide first, ``{scale}`` resolved.
    values : dict
        The variant's keys with their resolved values (the table's columns).
    source : str or None
        The absolute run directory of the learnt state (trials cells of ``from_run``).
    source_cell : str or None
        The pipeline cell whose run is the learnt state (trials cells of ``from_cell``).
    """

    id: str
    study: str
    kind: str
    variant: str
    seed_index: int
    seed: int
    trials: int
    iterations: int | None
    config: str | None
    overrides: tuple[str, ...]
    values: dict[str, Any] = field(default_factory=dict)
    source: str | None = None
    source_cell: str | None = None

    def digest(self) -> str:
        """SHA-256 of the definition (a finished cell is reused only if it is unchanged)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        raw = json.dumps(d, sort_keys=True, default=list).encode()
        return hashlib.sha256(raw).hexdigest()


def read_spec(path: Path) -> CampaignSpec:
    """Read and validate a campaign file (strict YAML, one-line errors naming the field)."""
    from softarm import fileload

    try:
        data = fileload.load_file(path, ("yaml",))
    except fileload.FileLoadError as exc:
        raise SpecError(f"campaign {exc.where}: cannot parse: {exc.detail}") from None
    except OSError as exc:
        raise SpecError(f"campaign {path}: cannot be read ({exc.strerror})") from None
    try:
        return CampaignSpec.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(top level)"
        raise SpecError(f"campaign {path}: {where}: {first['msg']}") from None


def load_cell_config(config: str | None, overrides: list[str] | tuple[str, ...]) -> Any:
    """The simulation config of a cell (stack sections and ``twin``): the ONE place the
    campaign loads configs (:func:`softarm.simconfig.load_config`).

    Raises
    ------
    SpecError
        If the file or an override is invalid (the message names the field).
    """
    from softarm.simconfig import load_config

    try:
        return load_config(Path(config) if config else None, list(overrides))
    except ConfigError as exc:
        raise SpecError(str(exc)) from None


def cell_seeds(root: int, n: int) -> list[int]:
    """The ``n`` cell seeds of seed indices 0..n-1, spawned from ``SeedSequence(root)``."""
    return [int(s.generate_state(1, np.uint32)[0]) for s in np.random.SeedSequence(root).spawn(n)]


def _dotted(obj: Any, key: str) -> Any:
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


def resolve_values(base: Any, variant: dict[str, Value]) -> dict[str, Any]:
    """The variant's values with every ``{scale: f}`` multiplied out against ``base``."""
    out: dict[str, Any] = {}
    for key, value in variant.items():
        if isinstance(value, Scale):
            try:
                ref = _dotted(base, key)
            except AttributeError:
                raise SpecError(f"variant key {key}: not a configuration field") from None
            if not isinstance(ref, int | float) or isinstance(ref, bool):
                raise SpecError(f"variant key {key}: {{scale}} needs a number, found {ref!r}")
            value = float(ref) * value.scale
        out[key] = value
    return out


def _variants(spec: CampaignSpec, study: Study) -> dict[str, dict[str, Value]]:
    """The study's variants by name: the listed ones, or a random sample of ``study.sample``."""
    if study.sample is None:
        names = list(spec.variants) if study.variants == "all" else study.variants
        return {v: spec.variants[v] for v in names}
    idx = [s.name for s in spec.studies].index(study.name)
    rng = np.random.default_rng([spec.seed, idx, 1])
    keys = sorted(study.sample.ranges)
    out: dict[str, dict[str, Value]] = {}
    for i in range(study.sample.n):
        out[f"sample{i:03d}"] = {k: float(rng.uniform(*study.sample.ranges[k])) for k in keys}
    return out


def expand(spec: CampaignSpec, spec_dir: Path) -> list[CellSpec]:
    """All cells of ``spec`` in run order (pipeline studies first), checked and resolved.

    Raises
    ------
    SpecError
        If an override or a variant does not give a valid configuration, or a ``from_cell``
        names no pipeline cell of the campaign.
    """
    config = str((spec_dir / spec.config).resolve()) if spec.config else None
    base = load_cell_config(config, spec.set)
    seeds = cell_seeds(spec.seed, spec.seeds)
    cells: list[CellSpec] = []
    for study in sorted(spec.studies, key=lambda s: s.kind != "pipeline"):
        source = str((spec_dir / study.from_run).resolve()) if study.from_run else None
        for vname, variant in _variants(spec, study).items():
            values = resolve_values(base, variant)
            over = (*spec.set, *(f"{k}={json.dumps(v)}" for k, v in values.items()), *study.set)
            load_cell_config(config, over)  # refuse a bad variant before anything runs
            for k in study.seeds if study.seeds is not None else range(spec.seeds):
                cells.append(
                    CellSpec(
                        id=f"{study.name}/{vname}/seed{k}",
                        study=study.name,
                        kind=study.kind,
                        variant=vname,
                        seed_index=k,
                        seed=seeds[k],
                        trials=study.trials,
                        iterations=study.iterations,
                        config=config,
                        overrides=over,
                        values=values,
                        source=source,
                        source_cell=study.from_cell,
                    )
                )
    pipeline_ids = {c.id for c in cells if c.kind == "pipeline"}
    for c in cells:
        if c.source_cell is not None and c.source_cell not in pipeline_ids:
            raise SpecError(f"cell {c.id}: from_cell {c.source_cell} is not a pipeline cell")
    return cells
