"""The controller never sees the twin's insides.

* Control-side packages never import the twin, neither directly (AST scan) nor through anything
  they import (a fresh interpreter imports the package and all its modules, then ``sys.modules``
  is checked).
* Task and learning code never reads the twin's judgement to decide anything: the score's fields
  are read only where they are recorded or counted for the report (AST scan), and a cycle trial
  whose judge raises still decides its validity and learning mask (behaviour, on the twin).
"""

from __future__ import annotations

import ast
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import softarm
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

ROOT = Path(softarm.__file__).resolve().parent
CONTROL_SIDE = ["control", "sysid", "ilc", "tasks", "model", "experiments"]
FORBIDDEN = ("softarm.twin", "softarm.sim.backend", "softarm.simconfig")
# every control-side package or module; softarm.pipeline joins once it exists
CONTROL_MODULES = [
    "softarm.allocation",
    "softarm.model",
    "softarm.sysid",
    "softarm.control",
    "softarm.ilc",
    "softarm.tasks",
    "softarm.supervisor",
    "softarm.runner",
    "softarm.experiments",
    "softarm.config",
] + (["softarm.pipeline"] if importlib.util.find_spec("softarm.pipeline") else [])

_PROBE = """
import importlib, json, pkgutil, sys
mod = importlib.import_module(sys.argv[1])
for info in pkgutil.walk_packages(getattr(mod, "__path__", []), mod.__name__ + "."):
    importlib.import_module(info.name)
print(json.dumps(sorted(m for m in sys.modules if m.startswith(tuple(sys.argv[2:])))))
"""


def _loaded_by(module: str) -> list[str]:
    """Forbidden modules in ``sys.modules`` of a fresh interpreter after importing ``module``
    and every module of it (if it is a package)."""
    res = subprocess.run(
        [sys.executable, "-c", _PROBE, module, *FORBIDDEN],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONPATH": str(ROOT.parent)},
        timeout=300,
    )
    return list(json.loads(res.stdout.strip().splitlines()[-1]))


def _imports(path: Path, top: Path = ROOT.parent) -> list[str]:
    """Every module ``path`` imports, relative imports resolved against the package path of
    ``path`` below ``top`` (the directory that holds the ``softarm`` package)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = []
    pkg = ".".join(path.relative_to(top).with_suffix("").parts[:-1])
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
    """The scanner itself works: an import of the twin is detected (absolute and relative). The
    probe is a module of a copy of the package layout under ``tmp_path``, never of the source
    tree, which the other scans read (possibly at the same time, on another test worker)."""
    fake = tmp_path / "softarm" / "control" / "_probe_tmp.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("from ..twin import core\nimport softarm.twin.params\n")
    names = _imports(fake, tmp_path)
    assert "softarm.twin.core" in names and "softarm.twin.params" in names


@pytest.mark.parametrize("module", CONTROL_MODULES)
def test_control_side_does_not_load_the_twin(module: str) -> None:
    """Importing the package and all its modules loads no twin module, even indirectly."""
    assert _loaded_by(module) == []


def test_the_load_check_sees_an_indirect_import() -> None:
    """The check fails where it should: the simulation's config loads the twin's parameters."""
    assert "softarm.twin.params" in _loaded_by("softarm.simconfig")


# --- the twin's judgement is a score, never an input ---------------------------------------------
SCORE_FIELDS = {"success", "cause", "landing_offset_m"}
# the functions that copy the score into the record or count it for the report
SCORE_READERS = {"score_record", "summarize", "learning_curves", "run_metrics", "run"}


def _score_reads(path: Path) -> list[tuple[str, int, str]]:
    """(function, line, field) of every read of a score field (attribute or string subscript)."""
    out: list[tuple[str, int, str]] = []

    def visit(node: ast.AST, func: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = child.name if isinstance(child, ast.FunctionDef) else func
            field = None
            if isinstance(child, ast.Attribute) and child.attr in SCORE_FIELDS:
                field = child.attr
            elif (
                isinstance(child, ast.Subscript)
                and isinstance(child.slice, ast.Constant)
                and child.slice.value in SCORE_FIELDS
                and isinstance(child.ctx, ast.Load)
            ):
                field = str(child.slice.value)
            if field is not None:
                out.append((func, child.lineno, field))
            visit(child, name)

    visit(ast.parse(path.read_text(encoding="utf-8")), "<module>")
    return out


def test_task_and_learning_code_never_reads_the_judgement() -> None:
    """In tasks/ and ilc/ a score field is read only by the functions that record or count it,
    and no module there imports the twin's scene (its judge)."""
    reads = []
    for sub in ("tasks", "ilc"):
        for path in sorted((ROOT / sub).rglob("*.py")):
            assert not [n for n in _imports(path) if n.startswith("softarm.twin")]
            reads += [(path.name, *r) for r in _score_reads(path)]
    bad = [r for r in reads if r[1] not in SCORE_READERS]
    assert not bad, f"task/learning code reads the score: {bad}"
    assert {r[1] for r in reads} >= {"score_record", "summarize"}  # the scan sees the readers


def test_score_scan_catches_a_reader(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("def decide(j, r):\n    return j.cause == 'no_seal' or r['success']\n")
    found = [(fn, fld) for fn, _, fld in _score_reads(f)]
    assert found == [("decide", "cause"), ("decide", "success")]


def _model() -> LPVModel:
    """A plausible identified model of the default arm (a parameter sheet, not the twin)."""

    def poly(*c: float) -> ParamPolynomial:
        return ParamPolynomial(c)

    a = AxisModel(eta=poly(8.0), T=poly(0.0032), d=poly(0.13), k=poly(4.6, 4.3))
    b = AxisModel(eta=poly(9.6, -1.45), T=poly(0.0031), d=poly(0.14), k=poly(4.6, 4.3))
    return LPVModel(0.2, 0.3479, (1.0, 1.2), a, b)


def _raise() -> None:
    raise AssertionError("the judge was asked")


@pytest.mark.parametrize("fault", [None, "[{kind: missed_pick, value: 40.0}]"])
def test_cycle_trial_decides_without_the_judge(fault: str | None) -> None:
    """A cycle trial whose judge raises decides validity and the learning mask from the
    measured vacuum alone; the twin's verdict, asked afterwards, agrees with the measurement."""
    from softarm.sim.cell import SimCell
    from softarm.simconfig import load_config
    from softarm.tasks import cycle as cy

    overrides = [] if fault is None else [f"twin.faults={fault}"]
    cfg = load_config(overrides=overrides)
    stack = cfg.stack()
    cycle = cy.build_cycle(
        stack.pick_and_place, cy.object_mass_kg(stack), (1.0, 1.2), dt_s=stack.timing.outer_dt_s
    )
    cycle = cycle.with_preroll(stack.pick_and_place.preroll_s)
    cell = SimCell(cfg, 0, _model(), cycle)
    judge, cell.trial.score = cell.trial.score, _raise  # type: ignore[assignment]
    zero = {a: np.zeros(cycle.trajectory.n_samples) for a in ("alpha", "beta")}
    out, rec = cell.trial.measure(zero, 0)
    assert judge is not None
    verdict = judge()  # the twin's judgement of the same trial, asked only now
    stop = cycle.trajectory.phase("I").stop - 1  # first lifted output after phase I
    assert out.valid and out.mask is not None
    after_pick = np.asarray(out.mask["alpha"], dtype=bool)[stop:]
    if fault is None:
        assert rec["measured"]["sealed"] and rec["measured"]["released"]
        assert rec["measured"]["deviation"] is None and after_pick.mean() > 0.9
        assert verdict.cause != "no_seal"
        assert not out.failed and rec["cycle_score_deg"] is not None
    else:
        assert not rec["measured"]["sealed"] and rec["measured"]["deviation"] == "missed_pick"
        assert not after_pick.any()  # only the pick is learnt
        assert verdict.cause == "no_seal"
        # failed by the stack's own measure: learnt from, never kept as the best
        assert out.failed and rec["cycle_score_deg"] is None
    assert math.isfinite(rec["eject_max_error_deg"]["alpha"])
    with pytest.raises(AssertionError, match="judge was asked"):
        cell.trial.run(zero, 0)  # the judge is wired: only the decision never asks it
