"""The twin's pick-and-place scene is built for the upright arm: a twin with another
``twin.mechanics.orientation`` is refused (exit 2, naming the field) before any stage runs."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from softarm.cli import app
from softarm.pipeline.errors import UserError
from softarm.sim.cell import TwinCell, cell_config, check_scene
from softarm.simconfig import load_config

runner = CliRunner()


@pytest.mark.parametrize("orientation", ["hanging", "lying", "[0, 0, 1]"])
def test_pick_and_place_refuses_a_twin_that_is_not_upright(
    orientation: str, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    args = ["pick-and-place", "--trials", "1", "--out", str(out),
            "--set", f"twin.mechanics.orientation={orientation}"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert "twin.mechanics.orientation" in res.output and "allowed: upright" in res.output
    assert "Traceback" not in res.output
    assert not (out / "lissajous").exists()  # refused before the first stage


def test_the_scene_check_accepts_upright_by_name_or_vector() -> None:
    for o in ("upright", "[-1, 0, 0]", "[-2, 0, 0]"):
        cfg = load_config(overrides=[f"twin.mechanics.orientation={o}"])
        check_scene(cfg)
        TwinCell(cfg).check_task("pick_and_place")
    hanging = load_config(overrides=["twin.mechanics.orientation=hanging"])
    TwinCell(hanging).check_task("track")  # other tasks run on any orientation
    with pytest.raises(UserError, match=r"twin\.mechanics\.orientation='hanging'"):
        cell_config(hanging)  # the scene itself is never built for it
