"""Run set-up of a command: the config validated, then the run directory opened
(:mod:`softarm.store`), the cell of ``--backend``, the completion record.

Run directories (see :mod:`softarm.store`):

* ``--out`` is refused when it is empty, ``/``, the home directory, the current directory or
  one of its parents, under a regular file, not writable, a non-empty directory that is not a
  softarm run, or a run held by another softarm process (the holder is named).
* An existing softarm run is refused unless ``--force`` (replace it) or ``--resume`` (continue
  it) is given. ``--force`` deletes only the files softarm wrote (listed in the run's ledger)
  and the directories it made that are then empty; any other file is kept and named.
* A run whose last session *failed* (its manifest ends with ``stopped`` and an ``error:``
  cause: bad input found late, a refused or failed run) is replaced by a plain rerun without
  ``--force``, so that the corrected command just works. A run stopped by Ctrl-C, SIGTERM or a
  kill is kept: it may be worth resuming, so replacing it needs ``--force``.
* ``--resume`` refuses changed settings (``--seed``, ``--set``, ``--config``) with the list of
  differing keys unless ``--allow-changed-config`` is given; then the new configuration is
  stored beside the old one and the change is recorded in the manifest.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer

from softarm.config import ConfigError, config_to_dict
from softarm.pipeline.errors import UserError
from softarm.results import append_manifest, provenance
from softarm.simconfig import SimConfig, load_config
from softarm.store import open_run, store_of


def setup_run(
    out: Path,
    force: bool,
    seed: int,
    config: Path | None,
    overrides: list[str] | None,
    resume: bool = False,
    allow_changed_config: bool = False,
    mcap: bool = False,
) -> tuple[SimConfig, Path]:
    """Validate the config, then open the run (see :func:`softarm.store.open_run`).

    A fresh run gets its marker, ``config.yaml``, ``provenance.json`` and a ``started`` line; a
    resumed one (``resume``) is compared with the stored settings (refused if they differ,
    unless ``allow_changed_config``) and gets a ``resumed`` line. Call it after every other
    input of the command was validated: ``force`` deletes at this point. The run stays locked
    until the command's :func:`guarded` ends. With ``mcap`` every signals file of the run is
    also written as MCAP. Returns the config and the run directory.
    """
    from softarm import logs_mcap

    cfg = load_config(config, overrides or [])
    if mcap and not logs_mcap.available():
        raise UserError("--mcap needs the mcap package: pip install 'softarm[mcap]'")
    store = open_run(
        out, force=force, resume=resume, allow_changed_config=allow_changed_config,
        config=config_to_dict(cfg), seed=seed, provenance=provenance(seed, sys.argv),
    )  # fmt: skip
    if store.kept:
        more = f" and {len(store.kept) - 3} more" if len(store.kept) > 3 else ""
        typer.echo(
            f"kept {len(store.kept)} file(s) softarm did not write in {store.dir}: "
            + ", ".join(store.kept[:3]) + more,
            err=True,
        )  # fmt: skip
    if mcap:
        logs_mcap.enable(store.dir)
    return cfg, store.dir


def finish_run(run_dir: Path, **info: Any) -> None:
    """Record in the run's manifest that the command completed."""
    st = store_of(run_dir)
    if st is not None and st.dir == Path(run_dir).resolve():
        st.complete(**info)
    else:
        append_manifest(Path(run_dir) / "manifest.jsonl", {"event": "completed", **info})


def echo_metrics(metrics: dict[str, Any], keys: list[str]) -> None:
    """Print the headline metrics of a run."""
    for k in keys:
        if k in metrics:
            typer.echo(f"  {k}: {metrics[k]}")


def open_cell(backend: str, options: list[str] | None, cfg: Any, seed: int) -> Any:
    """The cell of ``--backend`` (``--backend-option`` values: YAML scalars), closed at the end."""
    from softarm.backends.lifecycle import opened
    from softarm.backends.registry import BackendSpecError, make_cell
    from softarm.config import parse_overrides

    try:
        opts = parse_overrides(options or [])
    except ConfigError as exc:
        raise UserError(str(exc).replace("--set", "--backend-option")) from None
    try:
        return opened(make_cell(backend, cfg, seed, opts))
    except BackendSpecError as exc:
        raise UserError(str(exc)) from None


@dataclass(frozen=True)
class RunOptions:
    """The options every experiment command takes (see the module docstring)."""

    out: Path
    force: bool
    seed: int
    config: Path | None
    set_: list[str] | None
    mcap: bool = False
    backend: str = "sim"
    backend_option: list[str] | None = None
    resume: bool = False
    allow_changed_config: bool = False

    def setup(self, overrides: list[str] | None = None) -> tuple[SimConfig, Path]:
        """:func:`setup_run` with these options (``overrides`` replace ``--set``)."""
        sets = self.set_ if overrides is None else overrides
        return setup_run(self.out, self.force, self.seed, self.config, sets, self.resume,
                         self.allow_changed_config, self.mcap)  # fmt: skip

    def given_model(self, path: Path | None) -> Any:
        """``--model`` checked and loaded before the run directory is touched, or None."""
        from softarm.pipeline import load_model

        if path is not None and not path.is_file():
            raise UserError(f"--model: {path} does not exist")
        return load_model(path) if path is not None else None

    def model_for(self, model: Any, cfg: Any, cell: Any, run_dir: Path) -> Any:
        """``model``, else (``--resume``) the model this run identified, else a fresh
        identification on ``cell`` saved in the run (:func:`softarm.pipeline.model_or_identify`)."""
        from softarm.pipeline import load_model, model_or_identify

        saved = run_dir / "model.json"
        if model is None and self.resume and saved.is_file():
            model = load_model(saved)
        return model or model_or_identify(cfg, cell, None, run_dir, self.seed)

    def cell(self, cfg: Any) -> Any:
        """The pipeline cell of ``--backend`` (:func:`open_cell`)."""
        return open_cell(self.backend, self.backend_option, cfg, self.seed)
