"""Signals as MCAP, beside ``signals.h5``: a log that Foxglove opens and plots.

``softarm <command> --mcap`` (or :func:`enable` on a run directory) makes every
:func:`softarm.results.save_signals` of that run also write ``<stem>.mcap`` next to
``<stem>.h5``, through the run store's atomic write (so it is in the run's ledger and ``--force``
may delete it). The writer is the ``mcap`` package (Foxglove's), an optional extra:
``pip install 'softarm[mcap]'``.

Layout of the file:

* one **channel per signal group** (``/softarm/measured``, ``/softarm/command``,
  ``/softarm/info``, ``/softarm/truth``; empty groups get none), message encoding ``json``;
* each channel has a **jsonschema** schema listing its signals (number, integer, boolean, or an
  array of them for vector signals such as ``p_bar``), so Foxglove's plot panel offers them as
  ``/softarm/measured.alpha_rad`` or ``/softarm/measured.p_bar[0]``;
* one **message per outer step and channel**: ``{"time_s": t, name: value, …}``; a NaN or
  infinite value is written as ``null`` (JSON has no NaN; Foxglove shows a gap);
* **timestamps** ``log_time = publish_time = round(t·10⁹) + offset`` [ns] from the run's time
  axis ``time_s``; ``offset`` [ns] is 0 unless the axis starts below zero (MCAP times are
  unsigned), and is stored in the ``softarm.signals`` metadata record together with the
  attributes of the HDF5 file.
"""

from __future__ import annotations

import json
import math
import os
import weakref
from pathlib import Path
from typing import Any

import numpy as np

from softarm.runner import RunLog
from softarm.store import RunStore, atomic_path, open_stores, store_of

GROUPS = ("measured", "command", "info", "truth")
TOPIC_PREFIX = "/softarm/"
SCHEMA_PREFIX = "softarm.signals."
_RUNS: weakref.WeakSet[RunStore] = weakref.WeakSet()  # open runs that write MCAP


class McapUnavailable(RuntimeError):
    """``--mcap`` was asked for but the ``mcap`` package is not installed."""


def available() -> bool:
    """Whether the ``mcap`` writer can be imported."""
    try:
        import mcap.writer  # noqa: F401
    except ImportError:
        return False
    return True


def enable(run_dir: Path) -> None:
    """Write MCAP beside every signals file saved in the open run ``run_dir`` (and its
    sub-runs) until that run's store is closed.

    Raises
    ------
    McapUnavailable
        If the ``mcap`` package is missing (message names the extra to install).
    ValueError
        If no run is open at ``run_dir`` in this process.
    """
    if not available():
        raise McapUnavailable("--mcap needs the mcap package: pip install 'softarm[mcap]'")
    st = store_of(Path(run_dir))
    if st is None or st.dir != Path(os.path.abspath(run_dir)):
        raise ValueError(f"no run is open at {run_dir}")
    _RUNS.add(st)


def wanted(h5_path: Path) -> bool:
    """Whether ``h5_path`` lies in a still open run for which :func:`enable` was called."""
    p = Path(os.path.abspath(h5_path))
    return any(st in _RUNS and st.dir in p.parents for st in open_stores())


def _item_schema(arr: np.ndarray) -> dict[str, Any]:
    if arr.dtype == np.bool_:
        item: dict[str, Any] = {"type": "boolean"}
    elif np.issubdtype(arr.dtype, np.integer):
        item = {"type": "integer"}
    else:
        item = {"type": ["number", "null"]}
    for n in reversed(arr.shape[1:]):
        item = {"type": "array", "items": item, "minItems": n, "maxItems": n}
    return item


def group_schema(group: str, data: dict[str, np.ndarray]) -> dict[str, Any]:
    """The jsonschema of one group's messages (``time_s`` plus one property per signal)."""
    props = {"time_s": {"type": "number", "description": "run time axis [s]"}}
    props.update({k: _item_schema(np.asarray(v)) for k, v in data.items()})
    return {
        "title": f"{SCHEMA_PREFIX}{group}",
        "type": "object",
        "properties": props,
        "required": list(props),
    }


def _column(arr: np.ndarray) -> list[Any]:
    """Rows of ``arr`` as JSON values, non-finite floats as None."""
    a: np.ndarray = np.asarray(arr)
    if np.issubdtype(a.dtype, np.floating):
        a = a.astype(object)
        a[~np.isfinite(np.asarray(arr, dtype=float))] = None
    return list(a.tolist())


def write_mcap(path: Path, log: RunLog, attrs: dict[str, Any] | None = None) -> None:
    """Write the signals of ``log`` as MCAP at ``path`` (layout in the module docstring).

    Raises
    ------
    McapUnavailable
        If the ``mcap`` package is missing.
    """
    try:
        from mcap.writer import Writer
    except ImportError:
        raise McapUnavailable("writing MCAP needs: pip install 'softarm[mcap]'") from None
    t = np.asarray(log.time_s, dtype=float)
    offset_ns = max(0, -math.floor(float(t.min()) * 1e9)) if t.size else 0
    stamps = (np.round(t * 1e9).astype(np.int64) + offset_ns).tolist()
    meta = {k: str(v) for k, v in (attrs or {}).items()}
    meta.update(format="softarm.signals", version="1", time_offset_ns=str(offset_ns))
    with atomic_path(Path(path)) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="softarm")
        w.add_metadata("softarm.signals", meta)
        for group in GROUPS:
            data = getattr(log, group)
            if not data:
                continue
            schema = json.dumps(group_schema(group, data)).encode()
            sid = w.register_schema(f"{SCHEMA_PREFIX}{group}", "jsonschema", schema)
            cid = w.register_channel(f"{TOPIC_PREFIX}{group}", "json", sid)
            cols = {k: _column(v) for k, v in data.items()}
            times = t.tolist()
            for i, ns in enumerate(stamps):
                row = {"time_s": times[i], **{k: c[i] for k, c in cols.items()}}
                w.add_message(cid, ns, json.dumps(row, allow_nan=False).encode(), ns, i)
        w.finish()


def read_mcap(path: Path) -> dict[str, Any]:
    """Read a file written by :func:`write_mcap` back into arrays (tests, tools).

    Returns
    -------
    dict
        ``{"metadata": {...}, "log_time_ns": {group: ndarray}, group: {name: ndarray}}``;
        ``null`` values come back as NaN.
    """
    from mcap.reader import make_reader

    out: dict[str, Any] = {"metadata": {}, "log_time_ns": {}}
    rows: dict[str, list[dict[str, Any]]] = {}
    stamps: dict[str, list[int]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for m in reader.iter_metadata():
            out["metadata"][m.name] = dict(m.metadata)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            group = channel.topic.removeprefix(TOPIC_PREFIX)
            rows.setdefault(group, []).append(json.loads(message.data))
            stamps.setdefault(group, []).append(message.log_time)
    for group, rs in rows.items():
        names = [k for k in rs[0] if k != "time_s"]
        out[group] = {
            "time_s": np.array([r["time_s"] for r in rs], dtype=float),
            **{n: np.array([_nan(r[n]) for r in rs]) for n in names},
        }
        out["log_time_ns"][group] = np.array(stamps[group], dtype=np.int64)
    return out


def _nan(v: Any) -> Any:
    if v is None:
        return math.nan
    if isinstance(v, list):
        return [_nan(x) for x in v]
    return v
