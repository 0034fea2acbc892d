"""Robustness campaigns: many pipeline runs or trials over arm variants, objects and seeds, on
``dask.distributed`` (``softarm campaign SPEC.yaml --out DIR``).

* :mod:`softarm.campaign.spec`: the spec file and its expansion into cells (seeds spawned from
  one ``SeedSequence``);
* :mod:`softarm.campaign.cell`: one cell on a worker (its own run directory, its row last);
* :mod:`softarm.campaign.engine`: the dask side (local cluster or scheduler, warm-up plugin,
  dependencies, resumption);
* :mod:`softarm.campaign.table`: ``results.parquet``/``.csv`` and ``trials.parquet``/``.csv``.

``DIR`` holds ``config.yaml`` (the spec as validated), ``campaign.json`` (per study and variant:
trials, successes, failures by cause, worst (E) errors), the tables, ``figures/`` (success rate
per variant, error distributions; :mod:`softarm.report.campaign`) and ``cells/``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from softarm.campaign.engine import CampaignResult, client, finished, run_cells
from softarm.campaign.spec import CampaignSpec, CellSpec, SpecError, expand, read_spec

__all__ = [
    "CampaignResult",
    "CampaignSpec",
    "CellSpec",
    "SpecError",
    "expand",
    "read_spec",
    "run_campaign",
]

MARKER = "campaign.json"


def run_campaign(
    spec_path: Path,
    out: Path,
    *,
    scheduler: str | None = None,
    workers: int = 2,
    force: bool = False,
    resume: bool = False,
    allow_changed_config: bool = False,
    progress: Callable[[int, int], None] | None = None,
    echo: Callable[[str], None] = print,
    dask_client: Any = None,
) -> CampaignResult:
    """Run (or resume) the campaign of ``spec_path`` into ``out``.

    Parameters
    ----------
    spec_path : Path
        The campaign file (:mod:`softarm.campaign.spec`).
    out : Path
        The campaign directory (a softarm run; ``--resume`` continues it, skipping finished
        cells; ``--force`` replaces it, every cell rerun).
    scheduler : str, optional
        Address of a running dask scheduler; default a local cluster of ``workers`` processes.
    dask_client : distributed.Client, optional
        Use this client instead (tests).

    Raises
    ------
    SpecError
        If the spec is invalid (before anything is written).
    """
    from softarm.results import provenance
    from softarm.store import open_run

    spec = read_spec(spec_path)
    cells = expand(spec, spec_path.resolve().parent)
    store = open_run(
        out, force=force, resume=resume, allow_changed_config=allow_changed_config,
        config=spec.model_dump(mode="json"), seed=spec.seed,
        provenance=provenance(spec.seed, sys.argv), command=["campaign", str(spec_path)],
    )  # fmt: skip
    with store:
        kept = [k for k in store.kept if not k.startswith("cells/")]
        if kept:
            echo(f"kept {len(kept)} file(s) softarm did not write in {store.dir}")
        n_pipe = sum(c.kind == "pipeline" for c in cells)
        echo(f"campaign {spec.name}: {len(cells)} cells ({n_pipe} pipeline runs)")
        res = _run(cells, store, scheduler, workers, force, progress, dask_client)
        _finish(store, spec, cells, res)
        if not res.errors:
            store.complete(cells=len(res.rows))
    return res


def _run(
    cells: list[CellSpec],
    store: Any,
    scheduler: str | None,
    workers: int,
    force: bool,
    progress: Callable[[int, int], None] | None,
    dask_client: Any,
) -> CampaignResult:
    """The cells on the given client, or on one made for the campaign."""
    from softarm.campaign.table import write_tables

    def on_row(_row: dict[str, Any]) -> None:
        write_tables(store, cells)

    if dask_client is not None or len(finished(cells, store.dir, force)) == len(cells):
        return run_cells(cells, store.dir, dask_client, replace=force, progress=progress,
                         on_row=on_row)  # fmt: skip
    with client(scheduler, workers) as c:
        return run_cells(cells, store.dir, c, replace=force, progress=progress, on_row=on_row)


def _finish(store: Any, spec: CampaignSpec, cells: list[CellSpec], res: CampaignResult) -> None:
    """Tables, ``campaign.json`` and the figures from the rows on disk."""
    from softarm.campaign.table import summary_json, write_tables
    from softarm.report.campaign import make_figures

    rows = write_tables(store, cells)
    store.write_json(
        MARKER,
        {
            "name": spec.name,
            "cells": len(cells),
            "finished": len(rows),
            "errors": res.errors,
            "variants": {v: {k: str(x) for k, x in d.items()} for v, d in spec.variants.items()},
            "summary": summary_json(rows),
        },
    )
    make_figures(store.dir, title=spec.name)
