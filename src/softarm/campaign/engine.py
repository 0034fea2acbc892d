"""Running a campaign on ``dask.distributed``: a local cluster or a scheduler's address.

The coordinator (the ``softarm campaign`` process) holds the campaign directory ``DIR`` (a
softarm run: ``config.yaml`` is the spec, then the tables and figures); every cell runs in a
worker process into its own run directory ``DIR/cells/<study>/<variant>/seedK``
(:mod:`softarm.campaign.cell`). Trials cells of ``from_cell`` wait for their pipeline cell (a
dask dependency). Each worker loads the twin's compiled kernels once, when it starts
(:class:`WarmUp`, a worker plugin, so a restarted worker warms up again).

Finished cells (``row.json`` with the same definition) are not submitted again; a worker killed
mid-cell loses that cell's unfinished part only: the scheduler reruns the task elsewhere, which
resumes the cell's run. After each finished cell the tables are rewritten atomically from the
rows on disk (:func:`softarm.campaign.table.write_tables`), so even a killed coordinator leaves
a table of every finished cell.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from distributed import WorkerPlugin

from softarm.campaign.cell import cell_dir, finished_row, run_cell, warm_up
from softarm.campaign.spec import CellSpec

Progress = Callable[[int, int], None]


@dataclass
class CampaignResult:
    """What :func:`run_cells` did.

    Attributes
    ----------
    rows : dict
        Cell id → row of every finished cell.
    skipped : list of str
        Cells found finished and not run again.
    ran : list of str
        Cells run (or resumed) in this session.
    errors : dict
        Cell id → message of the cells whose task failed (no row; a rerun retries them).
    """

    rows: dict[str, dict[str, Any]] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    ran: list[str] = field(default_factory=list)
    errors: dict[str, str] = field(default_factory=dict)


class WarmUp(WorkerPlugin):  # type: ignore[misc]
    """Worker plugin: load the twin's kernels once per worker (also after a restart)."""

    name = "softarm-warm-up"

    def setup(self, worker: Any) -> None:
        """Called by dask when the plugin is registered and on every worker that joins."""
        worker.softarm_warm_up_s = warm_up()


@contextlib.contextmanager
def client(scheduler: str | None = None, workers: int = 2) -> Iterator[Any]:
    """A dask client: of the scheduler at ``scheduler``, else of a local cluster of
    ``workers`` processes (one thread each: a cell is single-threaded Python and numba)."""
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as c:
            yield c
        return
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as c,
    ):
        yield c


def _task(cell: CellSpec, out: str, replace: bool, *sources: dict[str, Any]) -> dict[str, Any]:
    """The dask task of one cell; ``sources`` are the rows of the cells it starts from."""
    bad = [s["cell"] for s in sources if s.get("status") != "ok"]
    if bad:
        return {"cell": cell.id, "status": "not run", "error": f"source {bad[0]} failed"}
    return run_cell(cell, out, replace)


def finished(cells: list[CellSpec], out: Path, replace: bool = False) -> dict[str, dict[str, Any]]:
    """Cell id → row of the cells of ``cells`` already finished in ``out`` (none if
    ``replace``)."""
    rows = {}
    for c in [] if replace else cells:
        row = finished_row(cell_dir(out, c.id), c.digest())
        if row is not None:
            rows[c.id] = row
    return rows


def run_cells(
    cells: list[CellSpec],
    out: Path,
    dask_client: Any,
    *,
    replace: bool = False,
    progress: Progress | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> CampaignResult:
    """Run every unfinished cell of ``cells`` on ``dask_client``; rows as they finish.

    ``replace`` reruns every cell afresh (``--force``); ``on_row`` is called in the coordinator
    after each finished cell (the tables are rewritten there). ``dask_client`` may be None when
    every cell is finished.
    """
    res = CampaignResult(rows=finished(cells, out, replace))
    res.skipped = list(res.rows)
    futures = _submit(cells, out, dask_client, replace, res)
    total, done = len(cells), len(res.rows)
    if progress is not None:
        progress(done, total)
    if not futures:
        return res
    from distributed import as_completed

    by_key = {f.key: cid for cid, f in futures.items()}
    for fut in as_completed(list(futures.values())):
        cid = by_key[fut.key]
        try:
            row = fut.result()
        except Exception as exc:  # the task raised (a bug, or the worker died too often)
            res.errors[cid] = f"{type(exc).__name__}: {exc}"
            continue
        if row.get("status") == "not run":
            res.errors[cid] = str(row["error"])
            continue
        res.rows[cid] = row
        res.ran.append(cid)
        done += 1
        if on_row is not None:
            on_row(row)
        if progress is not None:
            progress(done, total)
    return res


def _submit(
    cells: list[CellSpec], out: Path, dask_client: Any, replace: bool, res: CampaignResult
) -> dict[str, Any]:
    """Submit the unfinished cells (a ``from_cell`` after its source); cell id → future."""
    futures: dict[str, Any] = {}
    for c in cells:
        if c.id in res.rows:
            continue
        if c.source_cell is not None and c.source_cell not in futures:
            src = res.rows.get(c.source_cell)
            if src is None or src["status"] != "ok":
                res.errors[c.id] = f"source {c.source_cell} did not finish"
                continue
        if dask_client is None:
            raise ValueError("run_cells: unfinished cells need a dask client")
        if not futures:
            dask_client.register_plugin(WarmUp())
        deps = [futures[c.source_cell]] if c.source_cell in futures else []
        key = f"cell-{c.id}-{c.digest()[:12]}"
        futures[c.id] = dask_client.submit(_task, c, str(out), replace, *deps, key=key, pure=False)
    return futures
