"""Numbers of the user's arm, not the paper's: ``model frf`` at the model's own mid-range p̄ and
the fault matrix's held pose from the arm description (placement, p̄ range, pressure limit)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm.allocation import BellowsGeometry, xi, xi_inverse
from softarm.cli import app
from softarm.experiments.fault_matrix import HOLD_HEAD_FRACTION, hold_setpoints_bar
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.simconfig import load_config

runner = CliRunner()


def _model(path: Path, pbar_range: tuple[float, float]) -> Path:
    ax = AxisModel(
        eta=ParamPolynomial((8.0,)), T=ParamPolynomial((0.01,)),
        d=ParamPolynomial((0.1,)), k=ParamPolynomial((2.0, 10.0)),
    )  # fmt: skip
    LPVModel(0.2, 0.3479, pbar_range, ax, ax).save(path)
    return path


def test_model_frf_defaults_to_the_middle_of_the_models_range(tmp_path: Path) -> None:
    model = _model(tmp_path / "m.json", (0.2, 0.4))
    res = runner.invoke(app, ["model", "frf", str(model), "--freq-hz", "0.01"])
    assert res.exit_code == 0, res.output
    assert "p̄=0.3 bar" in res.output
    # at 0.01 Hz |G| is the static gain η/k(0.3) = 8/(2 + 10·0.3) = 1.6 rad/bar (to 0.1 %)
    res = runner.invoke(app, ["model", "frf", str(model), "--freq-hz", "0.01", "--json"])
    assert json.loads(res.output)["mag"][0] == pytest.approx(1.6, rel=1e-3)
    res = runner.invoke(app, ["model", "frf", str(model), "--pbar", "1.1"])
    assert res.exit_code == 2 and "--pbar 1.1 is outside the model's range" in res.output


def test_fault_matrix_hold_pose_for_the_paper_arm() -> None:
    sp = hold_setpoints_bar(load_config().stack())
    pbar, dpa, dpb = xi_inverse(*sp)
    assert float(pbar) == pytest.approx(1.1)
    assert (float(dpa), float(dpb)) == pytest.approx((0.2468, 0.0987), abs=1e-4)


@pytest.mark.parametrize(
    "overrides",
    [
        ["arm.bellows_angles_deg=[0, 100, 230]", "arm.pbar_range_bar=[0.2, 0.4]"],
        ["arm.pbar_range_bar=[0.2, 0.4]", "safety.max_pressure_bar=1.0"],
        ["arm.bellows_angles_deg=[10, 140, 250]"],
    ],
)
def test_fault_matrix_hold_pose_follows_the_arm(overrides: list[str]) -> None:
    """min(p) is the middle of the arm's p̄ range, Δp through the arm's own ξ points along 5:2,
    and Δp / HOLD_HEAD_FRACTION (or its mirror) brings the highest bellows exactly to the
    pressure limit."""
    cfg = load_config(overrides=overrides).stack()
    geometry = BellowsGeometry(tuple(cfg.arm.bellows_angles_deg))
    sp = hold_setpoints_bar(cfg)
    lo, hi = cfg.arm.pbar_range_bar
    mid, p_max = 0.5 * (lo + hi), cfg.safety.max_pressure_bar
    assert sp.min() == pytest.approx(mid, abs=1e-12)
    _, dpa, dpb = xi_inverse(*sp, geometry)
    assert float(dpa) / float(dpb) == pytest.approx(2.5, rel=1e-9)
    full = [xi(mid, s * dpa / HOLD_HEAD_FRACTION, s * dpb / HOLD_HEAD_FRACTION, geometry)
            for s in (1.0, -1.0)]  # fmt: skip
    assert float(np.max(full)) == pytest.approx(p_max, rel=1e-9)
    assert np.all(sp < p_max)
