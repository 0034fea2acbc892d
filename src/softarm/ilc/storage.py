"""Durable files for the learning driver: checksummed JSON states and an append-only manifest.

The writing itself is the run store's (:mod:`softarm.store`): one atomic write (temporary
file, fsync, rename, fsync of the directory) and one torn-line policy (a trailing fragment
without newline is ignored on read and removed before the next append; a corrupt complete line
is a :class:`StorageError`). This module adds the driver's canonical JSON: sorted keys, no
NaN/inf, Python's shortest round-trip floats, so arrays stored as lists of floats are restored
bit for bit and their SHA-256 recorded in the manifest identifies them.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from softarm.store import (
    StorageError,
    append_jsonl,
    atomic_write_bytes,
    read_jsonl,
    repair_torn_tail,
)

__all__ = [
    "StorageError",
    "append_record",
    "atomic_write_bytes",
    "atomic_write_json",
    "dumps",
    "read_json",
    "read_records",
    "sha256",
    "truncate_fragment",
]


def dumps(obj: Any) -> bytes:
    """Canonical JSON bytes (sorted keys, no NaN/inf allowed)."""
    return json.dumps(obj, sort_keys=True, allow_nan=False, separators=(",", ":")).encode()


def sha256(data: bytes) -> str:
    """Hex digest."""
    return hashlib.sha256(data).hexdigest()


def atomic_write_json(path: Path, obj: Any) -> str:
    """Atomically write ``obj`` as canonical JSON; returns the SHA-256 of the bytes written."""
    data = dumps(obj)
    atomic_write_bytes(path, data)
    return sha256(data)


def read_json(path: Path, expect_sha256: str | None = None) -> Any:
    """Read a JSON file, optionally checking its SHA-256.

    Raises
    ------
    StorageError
        If the checksum differs.
    """
    data = Path(path).read_bytes()
    if expect_sha256 is not None and sha256(data) != expect_sha256:
        raise StorageError(f"{path} does not match the checksum recorded in the manifest")
    return json.loads(data)


def append_record(path: Path, record: dict[str, Any]) -> None:
    """Append one canonical JSON line and fsync it (a torn tail is removed first)."""
    append_jsonl(Path(path), dumps(record))


def read_records(path: Path) -> list[dict[str, Any]]:
    """Complete lines of a JSONL manifest (see :func:`softarm.store.read_jsonl`).

    Raises
    ------
    StorageError
        If a newline-terminated line is not a JSON object (the file was altered, not cut).
    """
    return read_jsonl(Path(path))


def truncate_fragment(path: Path) -> int:
    """Remove a trailing incomplete line; returns the number of bytes removed."""
    return repair_torn_tail(Path(path))
