"""Durable files for the learning driver: atomic JSON writes and an append-only JSONL manifest.

* :func:`atomic_write_json` writes to a temporary name in the same directory, flushes and fsyncs
  it, renames it over the target (atomic on POSIX) and fsyncs the directory, so a reader sees
  either the old or the new file, never a partial one.
* :func:`append_record` appends one newline-terminated JSON line and fsyncs. A line counts only
  when complete: :func:`read_records` ignores a trailing fragment without its newline (a write
  interrupted by a crash) and :func:`truncate_fragment` removes it before new lines are appended.

JSON floats are written with Python's shortest round-trip representation, so arrays stored as
lists of floats are restored bit for bit.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path
from typing import Any


class StorageError(RuntimeError):
    """A run file is corrupt or inconsistent."""


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # directories cannot be opened on every platform
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def dumps(obj: Any) -> bytes:
    """Canonical JSON bytes (sorted keys, no NaN/inf allowed)."""
    return json.dumps(obj, sort_keys=True, allow_nan=False, separators=(",", ":")).encode()


def sha256(data: bytes) -> str:
    """Hex digest."""
    return hashlib.sha256(data).hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file, fsync, rename, fsync directory)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def atomic_write_json(path: Path, obj: Any) -> str:
    """Atomically write ``obj`` as JSON; returns the SHA-256 of the bytes written."""
    data = dumps(obj)
    atomic_write_bytes(path, data)
    return sha256(data)


def read_json(path: Path, expect_sha256: str | None = None) -> Any:
    """Read a JSON file, optionally checking its SHA-256."""
    data = path.read_bytes()
    if expect_sha256 is not None and sha256(data) != expect_sha256:
        raise StorageError(f"{path} does not match the checksum recorded in the manifest")
    return json.loads(data)


def append_record(path: Path, record: dict[str, Any]) -> None:
    """Append one complete JSON line and fsync it."""
    line = dumps(record) + b"\n"
    with open(path, "ab") as fh:
        fh.write(line)
        fh.flush()
        os.fsync(fh.fileno())


def read_records(path: Path) -> list[dict[str, Any]]:
    """Complete lines of a JSONL manifest; a trailing fragment without newline is ignored.

    Raises
    ------
    StorageError
        If a newline-terminated line is not valid JSON (the file was altered, not interrupted).
    """
    if not path.exists():
        return []
    data = path.read_bytes()
    complete = data[: data.rfind(b"\n") + 1]
    out: list[dict[str, Any]] = []
    for i, line in enumerate(complete.splitlines()):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            raise StorageError(f"{path}: line {i + 1} is not valid JSON") from exc
        if not isinstance(rec, dict):
            raise StorageError(f"{path}: line {i + 1} is not a JSON object")
        out.append(rec)
    return out


def truncate_fragment(path: Path) -> int:
    """Remove a trailing incomplete line; returns the number of bytes removed."""
    if not path.exists():
        return 0
    data = path.read_bytes()
    keep = data.rfind(b"\n") + 1
    removed = len(data) - keep
    if removed:
        with open(path, "r+b") as fh:
            fh.truncate(keep)
            fh.flush()
            os.fsync(fh.fileno())
    return removed
