"""The controller never sees the twin's insides: control-side packages never import the twin."""

from __future__ import annotations

import ast
from pathlib import Path

import softarm

ROOT = Path(softarm.__file__).resolve().parent
CONTROL_SIDE = ["control", "sysid", "ilc", "tasks", "model", "experiments"]
FORBIDDEN = ("softarm.twin", "softarm.backends.sim")


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = []
    pkg = ".".join(path.relative_to(ROOT.parent).with_suffix("").parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            names.append(mod)
            names += [f"{mod}.{a.name}" for a in node.names]
    return names


def test_control_side_never_imports_the_twin() -> None:
    checked = 0
    for sub in CONTROL_SIDE:
        for path in sorted((ROOT / sub).rglob("*.py")) if (ROOT / sub).exists() else []:
            checked += 1
            bad = [n for n in _imports(path) if n.startswith(FORBIDDEN)]
            assert not bad, f"{path.relative_to(ROOT)} imports {bad}"
    assert checked >= 5  # the scan saw the control-side modules


def test_scan_catches_a_violation(tmp_path: Path) -> None:
    """The scanner itself works: an import of the twin is detected (absolute and relative)."""
    fake = ROOT / "control" / "_probe_tmp.py"
    try:
        fake.write_text("from ..twin import core\nimport softarm.twin.params\n")
        names = _imports(fake)
        assert "softarm.twin.core" in names and "softarm.twin.params" in names
    finally:
        fake.unlink()
