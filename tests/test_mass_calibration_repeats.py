"""The mass calibration averages repeated hold pairs (issue 13, heavy objects on seed 14).

On the twin each hold is a trial of its own: the actuation gain drifts per trial (2 %) and the
mounted calibration load carries the per-trial load spread (``twin.disturbances.load_mass_rel``,
5 %). A single pair of holds put the gain of one campaign cell 7 % off, and with it every later
estimate. The twin's truth is used here only as the test's reference (the same calibration on
the twin without disturbances); the calibration itself reads measurements only.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from softarm.pipeline import build_cycle
from softarm.pipeline.mass_calibration import calibrate
from softarm.sim.cell import TwinCell
from softarm.simconfig import load_config
from softarm.twin.disturbances import draw
from tests.test_elongation import _sheet_model

# a run seed whose first trial's calibration load weighs 7.6 % more than stated (the campaign
# cell relearn-object/mass0.35/seed1 of campaigns/robustness.yaml)
SEED = 1685558656
PRIOR = "pick_and_place.object_mass_prior_kg=[0.05,0.35]"


def _gains(tmp: Path, pairs_max: int, disturbances: bool, stderr: float = 0.01) -> dict:
    sim = load_config(
        overrides=[
            PRIOR,
            f"pick_and_place.mass_estimation.calibration_pairs_max={pairs_max}",
            f"pick_and_place.mass_estimation.calibration_stderr_rel={stderr}",
            f"twin.disturbances.enabled={str(disturbances).lower()}",
        ]
    )
    model = _sheet_model()
    cfg = sim.stack()
    return calibrate(cfg, TwinCell(sim, seed=SEED), model, tmp, build_cycle(cfg, model))


def test_repeated_pairs_average_out_the_per_trial_load_and_gain(tmp_path: Path) -> None:
    sim = load_config()
    assert draw(sim.twin, SEED, 0).load_mass_factor > 1.06  # the case the test is about
    ref = _gains(tmp_path / "ref", 1, disturbances=False)
    one = _gains(tmp_path / "one", 1, disturbances=True)
    many = _gains(tmp_path / "many", 200, disturbances=True)  # until the stderr is 1 % of c
    assert one["pairs"] == [1] * len(one["gains"])
    assert all(8 <= n < 200 for n in many["pairs"])
    for c_ref, c1, cn, se in zip(
        ref["gains"], one["gains"], many["gains"], many["gain_stderr"], strict=True
    ):
        # one pair: the gain is off by about the first trial's load factor (estimates 5-7 % low)
        assert c1 / c_ref - 1 > 0.04
        # pairs until the standard error (from the pairs' own spread) is 1 % of the gain:
        # within 3 of them of the undisturbed twin's gain
        assert se <= 0.01 * cn
        assert cn == pytest.approx(c_ref, abs=3 * se)

    # the α balance of the gain tare: b_α the holds' mean without load, s_α its change with
    # the load; the per-trial drift and load spread average out as the gain's do (3 standard
    # errors from the pairs' own spread of the undisturbed twin's)
    for key, se_key in (("alpha_biases_nm", "alpha_bias_stderr_nm"),
                        ("alpha_slopes_nm_kg", "alpha_slope_stderr_nm_kg")):  # fmt: skip
        for v_ref, vn, se in zip(ref[key], many[key], many[se_key], strict=True):
            assert vn == pytest.approx(v_ref, abs=3 * se)
