"""Architecture rule: the controller uses only the identified model, never the simulated arm."""

from __future__ import annotations

import ast
from pathlib import Path

import softarm.control

CONTROL_DIR = Path(softarm.control.__file__).parent


def _imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def test_control_never_imports_the_twin() -> None:
    files = sorted(CONTROL_DIR.glob("*.py"))
    assert any(f.name == "feedback.py" for f in files)  # the scan really sees the package
    for f in files:
        bad = {
            m for m in _imported_modules(f) if m == "softarm.twin" or m.startswith("softarm.twin.")
        }
        assert not bad, f"{f.name} imports {sorted(bad)}"
