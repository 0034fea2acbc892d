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
    eps = max(e["model_error_rel"] for ax in ("alpha", "beta") for e in m["axes"][ax]["levels"])
    for ax in ("alpha", "beta"):
        a = m["axes"][ax]
        assert a["resonance_increasing"] is True  # paper Fig. 4
        assert a["k_linear_r2"] > 0.8  # paper Fig. 5: k close to linear in p̄
    # Within the fitted band the hold-out error is structural (the twin's viscoelastic, flexible
    # and pneumatic effects): the fits' own model-error level ε estimates it, so 3ε bounds it.
    assert m["holdout_frf_max_rel_error_fitted_band"] < 3 * eps
    assert m["identification_seconds"] < 300
