"""The run store: the one place where softarm writes run directories.

A run directory is recognisable by its marker, knows every file softarm wrote into it, and is
held by one writer at a time:

* ``.softarm-run.json`` (the *marker*, written first): format, version, command, creation time;
  in a sub-run (``RUN/identify``, ``RUN/joint``…) also the path of the sub-run inside its root.
* ``.softarm-ledger.jsonl``: append-only, one line per file or directory the store created
  (relative to the root). ``--force`` deletes only what the ledger lists, then the empty
  directories softarm created; every other file is kept and reported.
* ``.softarm-lock``: ``fcntl.flock`` for the whole command, with the holder (pid, command, start
  time) written into it, so that a second writer is refused at once with a message naming it.

Files are written atomically (a temporary file in the same directory, fsync, rename, fsync of
the directory) with the mode of a normal file (``0o666 & ~umask``). JSON-lines files have one
torn-line policy: a trailing fragment without its newline (a write cut by a crash) is ignored
on read and removed before the next append; a newline-terminated line that is not a JSON object
is a :class:`StorageError`.

Open a run with :func:`open_run` *after* the command validated its inputs (config, model,
data): opening with ``force`` is the moment files are deleted, so nothing is lost to a typo
found later. Path-based writers (:func:`atomic_write_bytes`, :func:`append_jsonl`,
:func:`atomic_path`) record into the ledger of the open store that contains the path, so code
that writes ``run_dir / "metrics.json"`` needs no store object.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import secrets
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

MARKER = ".softarm-run.json"
LEDGER = ".softarm-ledger.jsonl"
LOCK = ".softarm-lock"
MANIFEST = "manifest.jsonl"
CONFIG = "config.yaml"
PROVENANCE = "provenance.json"
FORMAT = "softarm.run"
VERSION = 1
INTERNAL = (MARKER, LEDGER, LOCK)
_TMP = re.compile(r"^\.(?P<name>.+)\.tmp-\d+-[0-9a-f]{8}$")
DIFF_SHOWN = 5


class StorageError(RuntimeError):
    """A run file is corrupt or inconsistent."""


class RunDirError(RuntimeError):
    """The run directory cannot be used (not a run, in use, protected, not writable…)."""


# --------------------------------------------------------------------------- primitives


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # directories cannot be opened on every platform
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path to write ``path`` through (for HDF5 and other writers that need a name).

    On leaving the block without an exception the temporary file is fsynced and renamed over
    ``path``; on an exception it is removed. The write is recorded in the open run's ledger.

    Parameters
    ----------
    path : Path
        The final file.

    Yields
    ------
    Path
        The temporary file (same directory, so the rename is atomic).
    """
    path = Path(path)
    _note_write(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: temp file, fsync, rename, fsync of the directory.

    The file gets the mode of a normal file (``0o666 & ~umask``); the write is recorded in the
    ledger of the open run that contains ``path``.
    """
    path = Path(path)
    _note_write(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, data)


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = _tmp_name(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def json_bytes(obj: Any) -> bytes:
    """Indented JSON of ``obj`` (numpy values as numbers and lists, NaN and inf as null)."""
    return (json.dumps(jsonable(obj), indent=2) + "\n").encode("utf-8")


def yaml_bytes(obj: Any) -> bytes:
    """YAML of ``obj`` in insertion order."""
    return yaml.safe_dump(obj, sort_keys=False).encode("utf-8")


def write_json(path: Path, obj: Any) -> None:
    """Atomic JSON file (see :func:`json_bytes`)."""
    atomic_write_bytes(path, json_bytes(obj))


def repair_torn_tail(path: Path) -> int:
    """Remove a trailing fragment without newline from ``path``; returns the bytes removed."""
    try:
        fh = open(path, "r+b")
    except FileNotFoundError:
        return 0
    with fh:
        size = fh.seek(0, os.SEEK_END)
        end = size
        while end > 0:
            start = max(0, end - 65536)
            fh.seek(start)
            chunk = fh.read(end - start)
            nl = chunk.rfind(b"\n")
            if nl >= 0:
                end = start + nl + 1
                break
            end = start
        if end == size:
            return 0
        fh.truncate(end)
        fh.flush()
        os.fsync(fh.fileno())
        return size - end


def append_jsonl(path: Path, line: bytes) -> None:
    """Append one JSON line (``line`` without newline) and fsync, after repairing a torn tail."""
    path = Path(path)
    _note_write(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    repair_torn_tail(path)
    with open(path, "ab") as fh:
        fh.write(line + b"\n")
        fh.flush()
        os.fsync(fh.fileno())


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The complete lines of a JSON-lines file; a trailing fragment without newline is ignored.

    Returns
    -------
    list of dict
        One record per newline-terminated line (empty if the file does not exist).

    Raises
    ------
    StorageError
        If a newline-terminated line is not a JSON object (the file was altered, not cut).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    complete = data[: data.rfind(b"\n") + 1]
    out: list[dict[str, Any]] = []
    for i, line in enumerate(complete.split(b"\n")[:-1]):
        try:
            rec = json.loads(line)
        except (ValueError, RecursionError) as exc:
            raise StorageError(f"{path}: line {i + 1} is not valid JSON") from exc
        if not isinstance(rec, dict):
            raise StorageError(f"{path}: line {i + 1} is not a JSON object")
        out.append(rec)
    return out


def _compact(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), default=str).encode()


def read_json_object(path: Path) -> dict[str, Any] | None:
    """The JSON object in ``path``, or ``None`` if missing, unreadable or not an object."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def read_marker(path: Path) -> dict[str, Any] | None:
    """The marker of run directory ``path``, or ``None`` if ``path`` is not a softarm run."""
    marker = read_json_object(Path(path) / MARKER)
    return marker if marker is not None and marker.get("format") == FORMAT else None


def is_run_dir(path: Path) -> bool:
    """Whether ``path`` is a softarm run directory (root or sub-run) that can be opened alone."""
    return read_marker(Path(path)) is not None


# --------------------------------------------------------------------------- open stores

_OPEN: list[RunStore] = []
_OPEN_LOCK = threading.RLock()


def open_stores() -> list[RunStore]:
    """The stores open in this process, oldest first."""
    with _OPEN_LOCK:
        return list(_OPEN)


def current() -> RunStore | None:
    """The store opened last and still open in this process (``None`` if none)."""
    with _OPEN_LOCK:
        return _OPEN[-1] if _OPEN else None


def store_of(path: Path) -> RunStore | None:
    """The innermost open store whose directory contains ``path``."""
    target = Path(os.path.abspath(path))
    with _OPEN_LOCK:
        best: RunStore | None = None
        for st in _OPEN:
            if target == st.dir or st.dir in target.parents:
                if best is None or len(st.dir.parts) > len(best.dir.parts):
                    best = st
        return best


def _note_write(path: Path) -> None:
    st = store_of(path)
    if st is not None:
        st.note(Path(os.path.abspath(path)))


# --------------------------------------------------------------------------- the store


class _Root:
    """What a root and its sub-runs share: the directory, the lock and the ledger."""

    def __init__(self, root: Path, lock_fd: int) -> None:
        self.dir = root
        self.lock_fd = lock_fd
        self.ledger = root / LEDGER
        self.files: set[str] = set()
        self.dirs: set[str] = set()
        self.mutex = threading.RLock()
        for rec in read_jsonl(self.ledger):
            if "file" in rec:
                self.files.add(str(rec["file"]))
            elif "dir" in rec:
                self.dirs.add(str(rec["dir"]))

    def add(self, kind: str, rel: str) -> None:
        seen = self.files if kind == "file" else self.dirs
        with self.mutex:
            if rel not in seen:
                repair_torn_tail(self.ledger)
                with open(self.ledger, "ab") as fh:
                    fh.write(_compact({kind: rel}) + b"\n")
                    fh.flush()
                    os.fsync(fh.fileno())
                seen.add(rel)

    def rewrite(self) -> None:
        lines = [_compact({"dir": d}) for d in sorted(self.dirs)]
        lines += [_compact({"file": f}) for f in sorted(self.files)]
        _atomic_write(self.ledger, b"".join(x + b"\n" for x in lines))

    def release(self) -> None:
        if self.lock_fd >= 0:
            with contextlib.suppress(OSError):
                os.ftruncate(self.lock_fd, 0)
            os.close(self.lock_fd)  # closing the descriptor releases the flock
            self.lock_fd = -1


class RunStore:
    """One open run directory (or sub-run), held exclusively until :meth:`close`.

    Obtain it from :func:`open_run` (or :meth:`child`); use it as a context manager. All paths
    given to its methods are relative to :attr:`dir`.

    Attributes
    ----------
    dir : Path
        The directory of this run (absolute).
    root : Path
        The root run directory (``dir`` itself unless this is a sub-run).
    resumed : bool
        Whether the run was opened to continue a previous session.
    kept : list of str
        Files found that softarm did not write (kept when the run was replaced).
    """

    def __init__(self, shared: _Root, rel: str, resumed: bool, allow_changed: bool) -> None:
        self._shared = shared
        self.root = shared.dir
        self.rel = rel
        self.dir = shared.dir / rel if rel else shared.dir
        self.resumed = resumed
        self.allow_changed_config = allow_changed
        self.kept: list[str] = []
        self.closed = False
        self.completed = False
        self.stopped: str | None = None
        self._children: list[RunStore] = []
        self._owns_root = not rel
        self._close_with: RunStore | None = None

    # -- ledger ---------------------------------------------------------------------------
    def _relroot(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix()

    def _ensure_dir(self, directory: Path) -> None:
        missing = []
        d = directory
        while d != self.root and not d.is_dir():
            missing.append(d)
            d = d.parent
        for m in reversed(missing):
            self._shared.add("dir", self._relroot(m))
            m.mkdir(exist_ok=True)

    def note(self, path: Path) -> None:
        """Record that softarm is about to write ``path`` (absolute, inside the run).

        Raises
        ------
        RunDirError
            If ``path`` exists and softarm did not write it (a user's file is never replaced),
            or it is one of the store's own files.
        """
        if self.closed:
            raise RunDirError(f"{self.dir}: the run store is closed")
        rel = self._relroot(path)
        if path.name in INTERNAL:
            raise RunDirError(f"{path}: reserved for the run store")
        if rel not in self._shared.files and os.path.lexists(path):
            raise RunDirError(
                f"{path}: exists and was not written by softarm; move it away and run again"
            )
        self._ensure_dir(path.parent)
        self._shared.add("file", rel)

    def path(self, rel: str) -> Path:
        """The absolute path of run file ``rel``, recorded in the ledger, its directory made.

        For writers that need a file name (HDF5, images); prefer :meth:`atomic` for those
        that can write to a temporary name.
        """
        p = self.dir / rel
        self.note(p)
        return p

    def atomic(self, rel: str) -> contextlib.AbstractContextManager[Path]:
        """:func:`atomic_path` for run file ``rel``."""
        return atomic_path(self.dir / rel)

    # -- writing --------------------------------------------------------------------------
    def write_bytes(self, rel: str, data: bytes) -> Path:
        """Write run file ``rel`` atomically; returns its path."""
        p = self.dir / rel
        atomic_write_bytes(p, data)
        return p

    def write_json(self, rel: str, obj: Any) -> Path:
        """Write ``obj`` as indented JSON (NaN and inf as null); returns the path."""
        return self.write_bytes(rel, json_bytes(obj))

    def write_yaml(self, rel: str, obj: Any) -> Path:
        """Write ``obj`` as YAML; returns the path.

        On a resumed run ``config.yaml`` is never rewritten: the same settings write nothing,
        others are refused (see :meth:`check_config`) or stored beside it.
        """
        if rel == CONFIG and self.resumed and (self.dir / CONFIG).is_file():
            self.check_config(obj)
            return self.dir / CONFIG
        return self.write_bytes(rel, yaml_bytes(obj))

    def append(self, rel: str, record: dict[str, Any]) -> None:
        """Append ``record`` as one JSON line to ``rel`` (torn tail repaired first)."""
        append_jsonl(self.dir / rel, json.dumps(jsonable(record)).encode("utf-8"))

    def read(self, rel: str) -> list[dict[str, Any]]:
        """The complete records of JSON-lines file ``rel`` (see :func:`read_jsonl`)."""
        return read_jsonl(self.dir / rel)

    def record(self, event: str, **info: Any) -> None:
        """Append ``{"event": event, "time": ..., **info}`` to this run's manifest."""
        self.append(MANIFEST, {"event": event, "time": _now(), **info})

    # -- resume ---------------------------------------------------------------------------
    def check_config(self, config: dict[str, Any], seed: int | None = None) -> list[str]:
        """Compare ``config`` (and ``seed``) with the run's stored settings.

        Returns
        -------
        list of str
            The differing dotted keys (empty if the same).

        Raises
        ------
        RunDirError
            If they differ and the run was not opened with ``allow_changed_config``. When it
            was, the new config is stored as ``config_resume_N.yaml`` and a ``config_changed``
            record with the difference is appended to the manifest.
        """
        old = _read_yaml(self.dir / CONFIG)
        diff = dotted_diff(old, jsonable(config))
        if seed is not None:
            prov = read_json_object(self.dir / PROVENANCE) or {}
            if prov.get("seed") != seed:
                diff["seed"] = (prov.get("seed"), seed)
        if not diff:
            return []
        keys = sorted(diff)
        shown = ", ".join(keys[:DIFF_SHOWN]) + (
            f" and {len(keys) - DIFF_SHOWN} more" if len(keys) > DIFF_SHOWN else ""
        )
        if not self.allow_changed_config:
            raise RunDirError(
                f"--resume: {self.dir}: settings differ from the run's: {shown}; "
                "give the same settings, or --allow-changed-config to continue anyway"
            )
        n = 1
        while (self.dir / f"config_resume_{n}.yaml").exists():
            n += 1
        name = f"config_resume_{n}.yaml"
        self.write_bytes(name, yaml_bytes(config))
        changes = {k: {"old": diff[k][0], "new": diff[k][1]} for k in keys}
        self.record("config_changed", config=name, changes=changes)
        return keys

    # -- sub-runs and life cycle ----------------------------------------------------------
    def child(
        self,
        name: str | Path,
        *,
        force: bool = False,
        resume: bool = False,
        allow_changed_config: bool = False,
        command: list[str] | None = None,
    ) -> RunStore:
        """A sub-run ``name`` sharing this run's lock and ledger (e.g. ``RUN/identify``).

        It gets its own marker, so it can be read (``softarm report``) or opened alone; its
        ``force`` deletes only ledger-listed files under it. Closed with its parent.
        """
        rel = Path(self.rel, name).as_posix() if self.rel else Path(name).as_posix()
        if rel.startswith("..") or Path(rel).is_absolute():
            raise RunDirError(f"{name}: a sub-run must lie inside {self.dir}")
        sub = RunStore(self._shared, rel, False, allow_changed_config)
        with _OPEN_LOCK:
            _OPEN.append(sub)
        self._children.append(sub)
        try:
            sub._claim(force, resume, command)
        except BaseException:
            sub.close()
            raise
        return sub

    def _claim(self, force: bool, resume: bool, command: list[str] | None) -> None:
        """Take this (sub-)run's directory: fresh, resumed or replaced (see :func:`open_run`)."""
        marker = read_marker(self.dir) if self.dir.is_dir() else None
        if resume:
            if marker is None:
                raise RunDirError(f"--resume: {self.dir} holds no softarm run")
            self.resumed = True
            return
        ours = marker is not None or self._owns_files()
        if ours and not force and not _failed(self.dir):
            raise RunDirError(
                f"--out {self.dir}: holds a softarm run; use --force to replace it "
                "or --resume to continue it"
            )
        if not ours and self.dir.is_dir() and self._foreign():
            raise RunDirError(
                f"--out {self.dir}: exists, is not empty and is not a softarm run directory "
                "(--force replaces only softarm runs); choose another --out (nothing was deleted)"
            )
        if ours:
            self._replace()
        self._ensure_dir(self.dir)
        _remove_stale_tmp(self.dir / MARKER)  # a killed claim's half-written marker
        info: dict[str, Any] = {"format": FORMAT, "version": VERSION}
        info |= {"command": command if command is not None else sys.argv[1:], "created": _now()}
        if self.rel:
            info["subrun"] = self.rel
        if self.rel:
            self._shared.add("file", f"{self.rel}/{MARKER}")  # deleted with the parent run
        _atomic_write(self.dir / MARKER, json.dumps(info, indent=2).encode())

    def _replace(self) -> None:
        """Delete the ledger-listed files under this run, then the empty directories."""
        sh = self._shared
        prefix = f"{self.rel}/" if self.rel else ""
        with sh.mutex:
            for rel in sorted(f for f in sh.files if f.startswith(prefix)):
                p = self.root / rel
                with contextlib.suppress(FileNotFoundError):
                    if p.is_dir() and not p.is_symlink():
                        continue  # the user replaced a file by a directory: not ours
                    p.unlink()
                _remove_stale_tmp(p)
                sh.files.discard(rel)
            for rel in sorted((d for d in sh.dirs if d.startswith(prefix)), reverse=True):
                with contextlib.suppress(OSError):
                    (self.root / rel).rmdir()  # only if empty: user files keep it
                if not (self.root / rel).exists():
                    sh.dirs.discard(rel)
            sh.rewrite()
        self.kept = self._foreign()

    def _owns_files(self) -> bool:
        prefix = f"{self.rel}/" if self.rel else ""
        return any(f.startswith(prefix) for f in self._shared.files)

    def _foreign(self) -> list[str]:
        """Files and empty directories under this run that softarm did not write."""
        sh = self._shared
        pre = f"{self.rel}/" if self.rel else ""
        return [
            e
            for e in _entries(self.dir)
            if pre + e not in sh.files and not (e.endswith("/") and pre + e[:-1] in sh.dirs)
        ]

    def stop(self, cause: str) -> None:
        """Record once that the run stopped early: ``interrupted``, ``terminated``, ``error: …``."""
        if self.closed or self.completed or self.stopped is not None:
            return
        self.stopped = cause
        with contextlib.suppress(OSError, RunDirError):
            self.record("stopped", cause=cause)

    def complete(self, **info: Any) -> None:
        """Record that the command completed."""
        self.record("completed", **info)
        self.completed = True

    def close(self) -> None:
        """Close the sub-runs, unregister, and release the lock if this store holds it."""
        if self.closed:
            return
        for sub in reversed(self._children):
            sub.close()
        self.closed = True
        with _OPEN_LOCK:
            if self in _OPEN:
                _OPEN.remove(self)
        if self._owns_root:
            self._shared.release()
        if self._close_with is not None:
            self._close_with.close()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if exc is not None:
            self.stop(stop_cause(exc))
        self.close()


# --------------------------------------------------------------------------- opening


def open_run(
    out: str | Path,
    *,
    force: bool = False,
    resume: bool = False,
    allow_changed_config: bool = False,
    config: dict[str, Any] | None = None,
    seed: int | None = None,
    provenance: dict[str, Any] | None = None,
    command: list[str] | None = None,
) -> RunStore:
    """Open run directory ``out`` for one command: checked, locked, marked, recorded.

    Call it only after the command validated its inputs (config, model, data files): with
    ``force`` this is where the previous run's files are deleted.

    Parameters
    ----------
    out : str or Path
        The run directory. Refused: an empty path, ``/``, the home directory, the current
        directory or one of its parents, a path under a regular file, an unwritable place, a
        non-empty directory that is not a softarm run, a run held by another writer.
    force : bool
        Replace an existing softarm run: delete the files its ledger lists and the empty
        directories softarm made; files softarm did not write are kept (:attr:`RunStore.kept`).
        Without ``force`` an existing run is refused unless its last session stopped with an
        error (a failed command does not block the corrected rerun).
    resume : bool
        Continue the run in ``out`` (which must hold one); ``config``/``seed`` are compared
        with the stored ones and a difference is refused (see :meth:`RunStore.check_config`).
    allow_changed_config : bool
        With ``resume``: accept changed settings, recorded in the manifest.
    config : dict, optional
        The resolved configuration, written to ``config.yaml`` (fresh run) or compared.
    seed : int, optional
        The seed, compared with ``provenance.json`` on resume.
    provenance : dict, optional
        Written to ``provenance.json`` (fresh run).
    command : list of str, optional
        The command recorded in the marker, the lock and the manifest (default ``sys.argv``).

    Returns
    -------
    RunStore
        The open run; a sub-run if ``out`` lies inside a run already open in this process.

    Raises
    ------
    RunDirError
        With one line naming ``out`` and what is allowed.
    """
    path = check_out(out)
    cmd = command if command is not None else sys.argv[1:]
    parent = store_of(path)
    if parent is not None and parent.dir == path:
        raise RunDirError(f"--out {out}: already open in this command")
    if parent is not None:
        st = parent.child(
            path.relative_to(parent.dir), force=force, resume=resume, command=cmd,
            allow_changed_config=allow_changed_config,
        )  # fmt: skip
    else:
        st = _open_alone(path, force, resume, allow_changed_config, cmd)
    try:
        if st.resumed:
            if config is not None:
                st.check_config(config, seed)
            st.record("resumed", command=cmd[:1])
        else:
            if config is not None:
                st.write_yaml(CONFIG, config)
            if provenance is not None:
                st.write_json(PROVENANCE, provenance)
            st.record("started", command=cmd[:1], **({"kept": st.kept} if st.kept else {}))
    except BaseException:
        st.close()
        raise
    return st


def check_out(out: str | Path) -> Path:
    """The absolute, resolved run directory ``out``, or :class:`RunDirError` if it is refused.

    Refused: an empty path, ``/``, the home directory, the current directory or one of its
    parents, an existing non-directory, a path under a regular file, an unwritable place.
    """
    text = str(out)
    if not text.strip():
        raise RunDirError("--out '': an empty path is not a run directory (unset variable?)")
    try:
        path = Path(os.path.abspath(text)).resolve()
        cwd = Path.cwd().resolve()
    except (OSError, RuntimeError) as exc:
        raise RunDirError(f"--out {text}: cannot be resolved ({exc})") from None
    if path == cwd or path in cwd.parents:
        raise RunDirError(
            f"--out {text}: is the current directory or one of its parents (an empty --out "
            "reads as .); give a directory below it"
        )
    if path == Path.home().resolve():
        raise RunDirError(f"--out {text}: is the home directory; give a run directory below it")
    for anc in (path, *path.parents):
        if not os.path.lexists(anc):
            continue
        if not anc.is_dir():
            where = "exists and is not a directory" if anc == path else f"is under the file {anc}"
            raise RunDirError(f"--out {text}: {where}; give a directory")
        if not os.access(anc, os.W_OK | os.X_OK):
            raise RunDirError(f"--out {text}: {anc} is not writable")
        break
    return path


def _open_alone(path: Path, force: bool, resume: bool, allow: bool, command: list[str]) -> RunStore:
    """Open ``path`` with no run open around it: as a root, or as a sub-run of its root."""
    marker = read_marker(path) if path.is_dir() else None
    sub = str(marker.get("subrun", "")) if marker else ""
    parts = Path(sub).parts
    if (
        sub
        and not Path(sub).is_absolute()
        and ".." not in parts
        and path.parts[-len(parts) :] == parts
    ):
        root = path.parents[len(parts) - 1]
        root_marker = read_marker(root)
        if root_marker is not None and not root_marker.get("subrun"):
            outer = _lock_root(root, command, allow)
            try:
                st = outer.child(sub, force=force, resume=resume, command=command,
                                 allow_changed_config=allow)  # fmt: skip
            except BaseException:
                outer.close()
                raise
            st._close_with = outer
            return st
    if resume and marker is None:
        raise RunDirError(f"--resume: {path} holds no softarm run")
    if path.is_dir() and marker is None and not (path / LOCK).exists() and _entries(path):
        raise RunDirError(
            f"--out {path}: exists, is not empty and is not a softarm run directory "
            "(--force replaces only softarm runs); choose another --out (nothing was deleted)"
        )
    st = _lock_root(path, command, allow)
    try:
        st._claim(force, resume, command)
    except BaseException:
        st.close()
        raise
    return st


def _lock_root(path: Path, command: list[str], allow: bool) -> RunStore:
    """Create ``path`` if needed, take its lock (or name the holder), register the root store."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        raise RunDirError(f"--out {path}: cannot be created ({exc.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = _read_holder(fd)
        os.close(fd)
        if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            raise RunDirError(f"--out {path}: cannot be locked ({exc.strerror})") from None
        raise RunDirError(f"--out {path}: in use by {holder}; wait for it or stop it") from None
    me = {"pid": os.getpid(), "command": ["softarm", *command], "started": _now()}
    os.ftruncate(fd, 0)
    os.pwrite(fd, _compact(me) + b"\n", 0)
    try:
        shared = _Root(path, fd)
    except BaseException:
        os.close(fd)
        raise
    st = RunStore(shared, "", False, allow)
    with _OPEN_LOCK:
        _OPEN.append(st)
    return st


def _read_holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0))
        cmd = " ".join(str(c) for c in info.get("command", []))
        return f"pid {info.get('pid')} ({cmd}, since {info.get('started')})"
    except (OSError, ValueError, AttributeError):
        return "another softarm process"


# --------------------------------------------------------------------------- helpers


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def stop_cause(exc: BaseException) -> str:
    """The ``stopped`` cause recorded for exception ``exc``."""
    if isinstance(exc, Terminated):
        return "terminated"
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    return f"error: {exc}" if str(exc) else f"error: {type(exc).__name__}"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that the runner's stop sequence (venting) runs."""


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy arrays and scalars as lists and numbers, NaN and inf as ``None``."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    tolist = getattr(obj, "tolist", None)
    if tolist is not None and type(obj).__module__ == "numpy":
        return jsonable(tolist())
    if isinstance(obj, float) and (obj != obj or obj in (float("inf"), float("-inf"))):
        return None
    return obj


def dotted_diff(old: Any, new: Any, prefix: str = "") -> dict[str, tuple[Any, Any]]:
    """The dotted keys where two nested mappings differ, with ``(old, new)`` values."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: dict[str, tuple[Any, Any]] = {}
        for k in sorted(set(old) | set(new), key=str):
            out |= dotted_diff(old.get(k), new.get(k), f"{prefix}{k}.")
        return out
    if isinstance(old, list | tuple) and isinstance(new, list | tuple):
        old, new = list(old), list(new)
    return {} if old == new else {prefix.rstrip(".") or "config": (old, new)}


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError, RecursionError):
        return None


def _remove_stale_tmp(path: Path) -> None:
    """Temporary files of an atomic write of ``path`` left by a crash."""
    with contextlib.suppress(OSError):
        for q in path.parent.iterdir():
            m = _TMP.match(q.name)
            if m and m.group("name") == path.name and q.is_file():
                q.unlink()


def _internal_tmp(name: str) -> bool:
    """Whether ``name`` is a temporary file of an atomic write of one of the store's own files
    (left when a process was killed inside that write, e.g. before its marker existed)."""
    m = _TMP.match(name)
    return m is not None and m.group("name") in INTERNAL


def _entries(directory: Path) -> list[str]:
    """Files and empty directories under ``directory`` except the store's own (relative): its
    internal files and their temporaries."""
    out = []
    for dirpath, dirnames, filenames in os.walk(directory):
        base = Path(dirpath)
        links = [d for d in dirnames if (base / d).is_symlink()]  # listed, never followed
        for name in [*filenames, *links]:
            if name not in INTERNAL and not _internal_tmp(name):
                out.append((base / name).relative_to(directory).as_posix())
        if not dirnames and not filenames and base != directory:
            out.append(base.relative_to(directory).as_posix() + "/")
    return sorted(out)


def _failed(directory: Path) -> bool:
    """Whether the run in ``directory`` stopped with an error after its last start."""
    try:
        records = read_jsonl(directory / MANIFEST)
    except StorageError:
        return False
    events = [r for r in records if r.get("event") in ("started", "stopped", "completed")]
    last = events[-1] if events else {}
    return last.get("event") == "stopped" and str(last.get("cause", "")).startswith("error")
