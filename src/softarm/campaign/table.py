"""The campaign's tables, rebuilt from the finished cells' rows on disk.

* ``results.parquet`` / ``results.csv``: one row per finished cell (:func:`cell.make_row`);
* ``trials.parquet`` / ``trials.csv``: one row per trial of every finished cell (success,
  cause, (E) and post-(E) max errors [deg], cycle RMS errors [deg], landing offset [m]).

Each file is written atomically through the campaign's run store.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from softarm.campaign.cell import cell_dir, finished_row
from softarm.campaign.spec import CellSpec

RESULTS = "results"
TRIALS = "trials"


def collect_rows(cells: list[CellSpec], out: Path) -> list[dict[str, Any]]:
    """The rows of the finished cells of ``cells`` (definition unchanged), in spec order."""
    rows = []
    for c in cells:
        row = finished_row(cell_dir(out, c.id), c.digest())
        if row is not None:
            rows.append(row)
    return rows


def _num(d: Any, axis: str) -> float | None:
    v = d.get(axis) if isinstance(d, dict) else None
    return None if v is None else float(v)


def _int(d: Any, key: str) -> int | None:
    v = d.get(key) if isinstance(d, dict) else None
    return None if v is None else int(v)


def trial_rows(row: dict[str, Any], out: Path) -> list[dict[str, Any]]:
    """One row per trial of the finished cell ``row`` (from its ``trials/manifest.jsonl``)."""
    from softarm.store import read_jsonl

    recs = read_jsonl(cell_dir(out, row["cell"]) / "trials" / "manifest.jsonl")
    recs = [r for r in recs if "trial" in r][: int(row["trials"])]
    out_rows = []
    for r in recs:
        land = r.get("landing_offset_m") or [None, None]
        out_rows.append(
            {
                "cell": row["cell"],
                "study": row["study"],
                "variant": row["variant"],
                "seed_index": row["seed_index"],
                "trial": int(r["trial"]),
                "success": bool(r["success"]),
                "cause": r.get("cause"),
                "eject_max_error_deg_alpha": _num(r.get("eject_max_error_deg"), "alpha"),
                "eject_max_error_deg_beta": _num(r.get("eject_max_error_deg"), "beta"),
                "post_eject_max_error_deg_alpha": _num(r.get("post_eject_max_error_deg"), "alpha"),
                "post_eject_max_error_deg_beta": _num(r.get("post_eject_max_error_deg"), "beta"),
                "return_max_error_deg_alpha": _num(r.get("return_max_error_deg"), "alpha"),
                "return_max_error_deg_beta": _num(r.get("return_max_error_deg"), "beta"),
                "rms_error_deg_alpha": _num(r.get("rms_error_deg"), "alpha"),
                "rms_error_deg_beta": _num(r.get("rms_error_deg"), "beta"),
                "landing_offset_m_x": None if land[0] is None else float(land[0]),
                "landing_offset_m_y": None if land[1] is None else float(land[1]),
                "setpoint_max_bar": _num(r.get("pressure"), "setpoint_max_bar"),
                "clamped_samples": _int(r.get("pressure"), "clamped_samples"),
                "measured_max_bar": _num(r.get("pressure"), "measured_max_bar"),
            }
        )
    return out_rows


def _write(store: Any, stem: str, rows: list[dict[str, Any]], schema: Any = None) -> list[Path]:
    """``stem.parquet`` and ``stem.csv`` of ``rows`` through ``store`` (atomic)."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows, schema=schema) if rows else pa.table({})
    paths = []
    with store.atomic(f"{stem}.parquet") as tmp:
        pq.write_table(table, tmp)
    paths.append(store.dir / f"{stem}.parquet")
    with store.atomic(f"{stem}.csv") as tmp:
        pcsv.write_csv(table, tmp)
    paths.append(store.dir / f"{stem}.csv")
    return paths


def write_tables(store: Any, cells: list[CellSpec]) -> list[dict[str, Any]]:
    """Rewrite the four table files of the campaign in ``store.dir``; returns the cell rows."""
    rows = collect_rows(cells, store.dir)
    _write(store, RESULTS, rows, _schema(rows))
    trials = [t for r in rows for t in trial_rows(r, store.dir)]
    _write(store, TRIALS, trials)
    return rows


def _schema(rows: list[dict[str, Any]]) -> Any:
    """A fixed schema for the cell rows (columns that are all null still get their type)."""
    import pyarrow as pa

    if not rows:
        return None
    types = {
        "seed_index": pa.int64(), "seed": pa.int64(), "trials": pa.int64(),
        "successes": pa.int64(), "max_consecutive_successes": pa.int64(),
        "joint_iterations": pa.int64(),
    }  # fmt: skip
    fields = []
    for key in rows[0]:
        if key in types:
            fields.append(pa.field(key, types[key]))
        elif key in ("seconds",) or key.endswith(("_worst", "_mean", "_rate")):
            fields.append(pa.field(key, pa.float64()))
        else:
            fields.append(pa.field(key, pa.string()))
    return pa.schema(fields)


def summary_json(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per study and variant: cells, trials, successes, worst (E) errors (``campaign.json``)."""
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        g = out.setdefault(r["study"], {}).setdefault(
            r["variant"],
            {"cells": 0, "trials": 0, "successes": 0, "failures": {}, "errors": 0,
             "eject_max_error_deg_worst": {"alpha": None, "beta": None}},
        )  # fmt: skip
        g["cells"] += 1
        g["trials"] += int(r["trials"])
        g["successes"] += int(r["successes"])
        g["errors"] += r["status"] != "ok"
        for cause, n in json.loads(r["failures"]).items():
            g["failures"][cause] = g["failures"].get(cause, 0) + n
        for a in ("alpha", "beta"):
            v = r[f"eject_max_error_deg_{a}_worst"]
            w = g["eject_max_error_deg_worst"][a]
            if v is not None and (w is None or v > w):
                g["eject_max_error_deg_worst"][a] = v
    return out
