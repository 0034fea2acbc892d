"""Strict reading of the structured files a user hands to softarm (YAML, JSON, TOML).

Every failure raises :class:`FileLoadError` with **one line** that names the file and, where the
parser knows it, the line and column (``file:line:column: message``). The callers turn it into
their own error type (``ConfigError``, ``ModelFileError``, ``TrajectoryError``) with the same text.

What is refused, and why:

* **Text that is not UTF-8** (the message gives the byte offset). A UTF-8 byte-order mark, as Excel
  and some Windows editors write it, is accepted and dropped.
* **Files above** ``max_bytes`` (default :data:`MAX_BYTES`, 8 MiB). The largest legitimate input
  is a waypoint file with thousands of waypoints (about 100 bytes each), well below 1 MiB; the limit
  stops a wrong file (a log, a binary) before it is parsed into memory.
* **Nesting deeper than** ``max_depth`` (default :data:`MAX_DEPTH`, 32 levels). The deepest
  legitimate document is the model file (``axes.alpha.eta.coeff_cov[i][j]``: 6 levels, plus free
  metadata). 32 keeps every recursive consumer (pydantic, ``json.dumps``, our own walks) far below
  Python's recursion limit of 1000, so a 100,000-deep JSON array or a 500-deep YAML list is a
  one-line error instead of a ``RecursionError``. YAML aliases are followed: a recursive alias
  (``&a [*a]``) and an alias "bomb" expanding to more than :data:`MAX_NODES` values are errors.
* **Duplicate keys** in YAML and JSON mappings (PyYAML and ``json`` silently keep the last one).
  TOML rejects them itself.
* **NaN and Infinity in JSON** (not JSON; Python's ``json`` accepts them by default).
* **Numbers that YAML 1.1 and YAML 1.2 read differently.** PyYAML implements YAML 1.1, where
  ``1_0`` is the integer 10, ``1:30`` is 90 (base 60), ``010`` is 8 (octal) and ``0b11`` is 3.
  Such a plain scalar is an error naming the value and what YAML 1.1 would have made of it
  (quote it to mean a string). Numbers follow YAML 1.2 (core schema): ``1e3`` is the float 1000
  (a string in YAML 1.1); ``yes``/``no``/``on``/``off`` are strings, only ``true``/``false`` are
  booleans (pydantic still accepts ``"on"`` for a boolean field). TOML's own ``1_000`` (digit
  grouping, defined by the TOML specification) is left as the specification says.
"""

from __future__ import annotations

import json
import re
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode, Node, ScalarNode

MAX_BYTES = 8 * 1024 * 1024
"""Default size limit of a structured input file [bytes] (see module docstring)."""
MAX_DEPTH = 32
"""Default nesting limit of a structured input (see module docstring)."""
MAX_NODES = 1_000_000
"""Largest number of values a document may expand to, aliases followed (see module docstring)."""

FORMATS: dict[str, str] = {".yaml": "yaml", ".yml": "yaml", ".json": "json", ".toml": "toml"}


class FileLoadError(ValueError):
    """A structured input file cannot be read; the one-line message names the file.

    ``str(err)`` is ``source:line:column: detail`` (or ``source: detail`` where no position is
    known); the parts are the attributes ``source``, ``line``, ``column`` (1-based or None),
    ``detail`` and, for text that is not UTF-8, ``offset`` (byte offset).
    """

    def __init__(
        self,
        source: str,
        detail: str,
        line: int | None = None,
        column: int | None = None,
        offset: int | None = None,
    ) -> None:
        self.source, self.detail, self.line, self.column, self.offset = (
            source, detail, line, column, offset,
        )  # fmt: skip
        super().__init__(f"{self.where}: {detail}")

    @property
    def where(self) -> str:
        """``source:line:column``, or ``source`` where no position is known."""
        return self.source if self.line is None else f"{self.source}:{self.line}:{self.column or 1}"

    @property
    def at(self) -> str:
        """`` (line L, column C)`` or the empty string."""
        return "" if self.line is None else f" (line {self.line}, column {self.column or 1})"


def decode_utf8(raw: bytes, source: str) -> str:
    """Decode ``raw`` as UTF-8, dropping a leading byte-order mark.

    Raises
    ------
    FileLoadError
        Naming ``source`` and the byte offset of the first invalid byte (attribute ``offset``).
    """
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        detail = (
            f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at byte offset {exc.start} "
            "(save the file as UTF-8)"
        )
        raise FileLoadError(source, detail, offset=exc.start) from None


def read_text(path: str | Path, *, max_bytes: int = MAX_BYTES) -> str:
    """Read a UTF-8 text file of at most ``max_bytes`` bytes (``FileLoadError`` naming it)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise FileLoadError(str(p), f"cannot read: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:
        raise FileLoadError(str(p), f"larger than the limit of {max_bytes} bytes for this input")
    return decode_utf8(raw, str(p))


# --- YAML ----------------------------------------------------------------------------------------
_INT, _FLOAT, _BOOL, _STR = (f"tag:yaml.org,2002:{t}" for t in ("int", "float", "bool", "str"))
_AMBIGUOUS = "tag:softarm,2024:ambiguous-number"
_INT12 = re.compile(r"^[-+]?(0|[1-9][0-9]*)$|^0x[0-9a-fA-F]+$")
_FLOAT12 = re.compile(
    r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$|^[-+]?\.(inf|Inf|INF)$|^\.(nan|NaN|NAN)$"
)
_LEADING_ZERO = re.compile(r"^[-+]?0[0-9]+$")
_BOOL12 = {"true", "True", "TRUE", "false", "False", "FALSE"}


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 numbers, duplicate-key errors and a nesting limit."""

    max_depth = MAX_DEPTH

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def resolve(self, kind: type[Node], value: Any, implicit: Any) -> Any:
        tag = super().resolve(kind, value, implicit)
        if kind is not ScalarNode or not implicit[0]:
            return tag
        if tag in (_INT, _FLOAT):
            if _INT12.match(value):
                return _INT
            if _LEADING_ZERO.match(value) or not _FLOAT12.match(value):
                return _AMBIGUOUS
            return _FLOAT
        if tag == _BOOL and value not in _BOOL12:
            return _STR
        if tag == _STR and _FLOAT12.match(value):
            return _FLOAT
        return tag

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        self._depth += 1
        try:
            if self._depth > self.max_depth:
                raise yaml.composer.ComposerError(
                    None, None, f"nested deeper than {self.max_depth} levels",
                    self.peek_event().start_mark,
                )  # fmt: skip
            node = super().compose_node(parent, index)
            assert node is not None  # an event follows, or compose_node is not called
            return node
        finally:
            self._depth -= 1

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                dup = key in seen
                seen.add(key)
            except TypeError:
                continue  # unhashable: the base constructor reports it
            if dup:
                raise ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


def _ambiguous(loader: _StrictLoader, node: ScalarNode) -> Any:
    try:
        old: Any = yaml.safe_load(node.value)
    except yaml.YAMLError:  # pragma: no cover - the value resolved as a YAML 1.1 number
        old = "a number"
    raise ConstructorError(
        None, None,
        f"{node.value!r} is not a number in YAML 1.2 and YAML 1.1 reads it as {old!r}; "
        "write the number plainly (e.g. 10, 1.5e3) or quote the value to mean a string",
        node.start_mark,
    )  # fmt: skip


_StrictLoader.add_constructor(_AMBIGUOUS, _ambiguous)


def _yaml_error(exc: yaml.YAMLError, source: str) -> FileLoadError:
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        what = " ".join(str(p) for p in (exc.context, exc.problem) if p)
        if mark is None:
            return FileLoadError(source, f"invalid YAML: {what}")
        return FileLoadError(source, f"invalid YAML: {what}", mark.line + 1, mark.column + 1)
    return FileLoadError(source, f"invalid YAML: {' '.join(str(exc).split())}")


def parse_yaml(text: str, source: str, *, max_depth: int = MAX_DEPTH) -> Any:
    """Parse YAML text strictly (see module docstring); ``FileLoadError`` naming ``source``."""
    try:
        loader = _StrictLoader(text)  # the reader checks the characters here
        loader.max_depth = max_depth
        try:
            data = loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, source) from None
    except RecursionError:
        raise FileLoadError(source, f"nested deeper than {max_depth} levels") from None
    check_structure(data, source, max_depth=max_depth)
    return data


# --- JSON and TOML -------------------------------------------------------------------------------
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")


def _bracket_depth(text: str) -> int:
    """Deepest bracket nesting of JSON text, strings removed (without recursion)."""
    brackets = _NOT_BRACKET.sub("", _JSON_STRING.sub("", text)).encode("ascii")
    if not brackets:
        return 0
    b = np.frombuffer(brackets, dtype=np.uint8)
    step = np.where((b == ord("[")) | (b == ord("{")), 1, -1)
    return int(np.max(np.cumsum(step)))


def _no_duplicates(source: str) -> Callable[[list[tuple[str, Any]]], dict[str, Any]]:
    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                raise FileLoadError(source, f"invalid JSON: duplicate key {k!r}")
            out[k] = v
        return out

    return hook


def _no_constant(source: str) -> Callable[[str], Any]:
    def hook(name: str) -> Any:
        raise FileLoadError(source, f"invalid JSON: {name} is not a JSON number")

    return hook


def _finite_float(source: str) -> Callable[[str], float]:
    def hook(text: str) -> float:
        v = float(text)
        if not np.isfinite(v):
            raise FileLoadError(source, f"invalid JSON: {text} overflows a double (max ~1.8e308)")
        return v

    return hook


def parse_json(text: str, source: str, *, max_depth: int = MAX_DEPTH) -> Any:
    """Parse JSON text strictly (see module docstring); ``FileLoadError`` naming ``source``."""
    if _bracket_depth(text) > max_depth:
        raise FileLoadError(source, f"nested deeper than {max_depth} levels")
    try:
        data = json.loads(
            text,
            object_pairs_hook=_no_duplicates(source),
            parse_constant=_no_constant(source),
            parse_float=_finite_float(source),
        )
    except json.JSONDecodeError as exc:
        raise FileLoadError(source, f"invalid JSON: {exc.msg}", exc.lineno, exc.colno) from None
    except RecursionError:
        raise FileLoadError(source, f"nested deeper than {max_depth} levels") from None
    check_structure(data, source, max_depth=max_depth)
    return data


def parse_toml(text: str, source: str, *, max_depth: int = MAX_DEPTH) -> Any:
    """Parse TOML text (``FileLoadError`` naming ``source``; nesting limit as for JSON)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FileLoadError(source, f"invalid TOML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise FileLoadError(source, f"nested deeper than {max_depth} levels") from None
    check_structure(data, source, max_depth=max_depth)
    return data


_PARSERS: dict[str, Callable[..., Any]] = {
    "yaml": parse_yaml,
    "json": parse_json,
    "toml": parse_toml,
}


def check_structure(data: Any, source: str, *, max_depth: int = MAX_DEPTH) -> None:
    """Refuse data nested deeper than ``max_depth``, recursive, or expanding to > MAX_NODES values.

    Iterative (no recursion); shared sub-trees (YAML aliases) are measured once.
    """
    depth: dict[int, int] = {}
    size: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[Any, bool]] = [(data, False)]
    while stack:
        obj, done = stack.pop()
        kids = list(obj.values()) if isinstance(obj, dict) else obj
        if not isinstance(obj, dict | list):
            continue
        i = id(obj)
        if done:
            on_path.discard(i)
            inner = [c for c in kids if isinstance(c, dict | list)]
            depth[i] = 1 + max((depth[id(c)] for c in inner), default=0)
            size[i] = len(kids) + sum(size[id(c)] for c in inner)
            if depth[i] > max_depth:
                raise FileLoadError(source, f"nested deeper than {max_depth} levels")
            if size[i] > MAX_NODES:
                raise FileLoadError(source, f"expands to more than {MAX_NODES} values (aliases?)")
            continue
        if i in depth:
            continue
        if i in on_path:
            raise FileLoadError(source, "recursive structure (an alias refers to itself)")
        if len(on_path) >= max_depth:
            raise FileLoadError(source, f"nested deeper than {max_depth} levels")
        on_path.add(i)
        stack.append((obj, True))
        stack.extend((c, False) for c in kids if isinstance(c, dict | list) and id(c) not in depth)


def parse_text(text: str, fmt: str, source: str, *, max_depth: int = MAX_DEPTH) -> Any:
    """Parse ``text`` as ``fmt`` ("yaml", "json" or "toml"); ``FileLoadError`` naming ``source``."""
    if fmt not in _PARSERS:
        raise ValueError(f"fmt must be one of {sorted(_PARSERS)}, got {fmt!r}")
    return _PARSERS[fmt](text, source, max_depth=max_depth)


def load_file(
    path: str | Path,
    formats: tuple[str, ...] = ("yaml", "json", "toml"),
    *,
    max_bytes: int = MAX_BYTES,
    max_depth: int = MAX_DEPTH,
) -> Any:
    """Read and parse a structured file, the format taken from its suffix (see :data:`FORMATS`).

    Parameters
    ----------
    path : path-like
        The file.
    formats : tuple of str
        The formats this input accepts; another suffix is an error listing them.
    max_bytes, max_depth : int
        Size [bytes] and nesting limits.

    Raises
    ------
    FileLoadError
        One line naming the file (and line/column where known).
    """
    p = Path(path)
    fmt = FORMATS.get(p.suffix.lower())
    if fmt not in formats:
        allowed = ", ".join(s for s, f in FORMATS.items() if f in formats)
        raise FileLoadError(str(p), f"unknown format {p.suffix!r}; use {allowed}")
    return parse_text(read_text(p, max_bytes=max_bytes), fmt, str(p), max_depth=max_depth)
