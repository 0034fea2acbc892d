"""End to end on the twin: identify, then predict a fresh stepped sine at a held-out p̄."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from softarm.cli import app


@pytest.mark.slow
def test_identify_on_the_twin_with_holdout(tmp_path: Path) -> None:
    out = tmp_path / "id"
    r = CliRunner().invoke(app, ["identify", "--out", str(out), "--seed", "3"])
    assert r.exit_code == 0, r.output
    for name in (
        "model.json",
        "metrics.json",
        "data.csv",
        "holdout.csv",
        "signals.h5",
        "figures/holdout.png",
        "figures/bode_alpha.png",
        "figures/params_beta.png",
    ):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    assert m["holdout"]["pbar_in_fit"] is False
    assert m["delay_check"]["consistent"] is True
    # Bounds from the default twin at seeds 0, 1, 2 (softarm identify --seed N, 2025-12):
    #   k R² 0.974..0.993, hold-out max rel. error 0.83..0.87 (all) and 0.18..0.20 (fitted band),
    #   ε 0.069..0.070, dropped 8.3 and 10 Hz at every seed. The errors are structural (the twin's
    #   flexible mode, viscoelasticity and pressure loop), not noise: the seed spread is ~0.03, so
    #   each bound is the largest seen plus about twice the seed-to-seed range.
    for ax in ("alpha", "beta"):
        a = m["axes"][ax]
        assert a["resonance_increasing"] is True  # paper Fig. 4
        assert a["k_linear_r2"] > 0.95  # paper Fig. 5: k close to linear in p̄
        assert 0.03 < a["model_error_rel"] < 0.12
        # the top of the band (10 Hz: the 20 Hz link mode lifts the tip by a third) is outside
        # the third-order structure; the resonance near 6 Hz is kept
        assert 10.0 in a["dropped_freq_hz"]
        assert min(a["dropped_freq_hz"]) > max(a["resonance_hz"])
    assert m["holdout_frf_max_rel_error_fitted_band"] < 0.25
    assert m["holdout_frf_max_rel_error"] < 1.0
    assert m["identification_seconds"] < 300
