"""The README's "Python API" snippet, run verbatim (from a scratch directory)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def python_api_snippet() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "the Python API section has exactly one code block"
    return blocks[0]


def test_readme_python_api_snippet_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = python_api_snippet()
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    finally:
        os.chdir(cwd)
    out = capsys.readouterr().out
    m = re.search(r"(\d+) of (\d+) pick-and-place trials", out)
    assert m is not None and int(m.group(2)) == 5
    assert (tmp_path / "runs" / "api" / "pp" / "metrics.json").is_file()
    assert (tmp_path / "runs" / "api" / "carry" / "learning" / "manifest.jsonl").is_file()
