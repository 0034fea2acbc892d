"""The import graph of ``softarm``: no module cycles, no subpackage cycles, thin CLI modules.

Every ``import`` statement counts, including those inside functions (a lazy import is still a
dependency), except those under ``if TYPE_CHECKING:`` (never executed). ``from softarm.a import
b`` depends on the module ``softarm.a.b`` when that is a module, else on ``softarm.a``. A
package's ``__init__`` is the module ``softarm.a``.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "softarm"
CLI_MODULES = sorted(p.stem for p in PKG.glob("cli*.py"))


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def import_graph() -> dict[str, set[str]]:
    """Module → the softarm modules it imports (anywhere in its body)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        typing_only = {
            id(n)
            for block in ast.walk(tree)
            if isinstance(block, ast.If) and ast.unparse(block.test).endswith("TYPE_CHECKING")
            for stmt in block.body
            for n in ast.walk(stmt)
        }
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [
                    f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in mods else node.module
                    for a in node.names
                ]
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t.startswith("softarm") and t != name:
                    graph[name].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _subpackage(mod: str) -> str:
    parts = mod.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else mod


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_import_cycles() -> None:
    assert cycles(import_graph()) == []


def test_no_subpackage_import_cycles() -> None:
    """softarm.X depends on softarm.Y through any module: this graph has no cycle either.

    The package root ``softarm`` (its ``__init__``) and the command-line modules (``cli*``, which
    sit on top of everything) are left out: everything may depend on the version string.
    """
    sub: dict[str, set[str]] = {}
    for mod, deps in import_graph().items():
        a = _subpackage(mod)
        if a == "softarm":
            continue
        for d in deps:
            b = _subpackage(d)
            if b != a and b != "softarm":
                sub.setdefault(a, set()).add(b)
    assert cycles(sub) == []


SUPPORT = {"softarm.cli_common", "softarm.cli_guard", "softarm.cli_run"}


def test_cli_modules_import_no_other_cli_module() -> None:
    """Commands are thin: only ``softarm.cli`` (the app) assembles the command modules; a command
    module imports ``softarm.cli_common`` and no other command; the support modules
    (``cli_common``, ``cli_guard``, ``cli_run``) import no command."""
    graph = import_graph()
    for name in CLI_MODULES:
        mod = f"softarm.{name}"
        if mod == "softarm.cli":
            continue
        others = {d for d in graph[mod] if d.split(".")[-1].startswith("cli")}
        allowed = SUPPORT if mod in SUPPORT else {"softarm.cli_common"}
        assert others <= allowed, (name, others)


def test_cli_modules_are_short() -> None:
    for name in CLI_MODULES:
        n = len((PKG / f"{name}.py").read_text(encoding="utf-8").splitlines())
        assert n <= 150, (name, n)
