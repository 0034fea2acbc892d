"""The pipeline from Python, on the fake arm: the same functions the CLI calls.

The fake arm (:class:`softarm.backends.fake.FakeCell`) is the paper's linear model with known
parameters, so what the pipeline identifies and how it tracks can be checked against truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from softarm import pipeline
from softarm.backends.fake import FakeCell
from softarm.config import load_stack_config
from softarm.model.params import AxisParams

TRUE = AxisParams(eta=8.0, T=0.003, d=0.135, k=9.4)  # about the twin's at p̄ = 1.1 bar


@pytest.fixture(scope="module")
def cfg():  # type: ignore[no-untyped-def]
    # two levels and no hold-out keep the experiment short; the fake has no p̄ dependence
    return load_stack_config(
        overrides=[
            "experiments.identification.n_levels=2",
            "experiments.identification.holdout_pbar_bar=null",
            "experiments.identification.delay_s=0",  # the fake measures without latency
            "learning.iterations=4",
            "learning.repeats=2",
        ]
    )


@pytest.fixture(scope="module")
def cell() -> FakeCell:
    return FakeCell(TRUE, TRUE, link_mass_kg=0.2, radius_m=0.3479)


@pytest.fixture(scope="module")
def model(cfg, cell):  # type: ignore[no-untyped-def]
    return pipeline.identify(cfg, cell).value


def test_decouple_on_the_fake_has_no_cross_coupling(cfg, cell) -> None:  # type: ignore[no-untyped-def]
    res = pipeline.decouple(cfg, cell)
    cc = res.metrics["cross_coupling"]
    # the fake's axes are exactly decoupled: only the fit's leakage between the two tones
    assert max(cc.values()) < 1e-3
    assert {"lissajous", "signals"} <= set(res.figures)


def test_identify_on_the_fake_recovers_its_parameters(model) -> None:  # type: ignore[no-untyped-def]
    for axis in ("alpha", "beta"):
        p = model.axis_params(axis, 1.1)
        # noise-free data: the fit is limited by the estimator's ZOH/delay handling only
        assert p.k == pytest.approx(TRUE.k, rel=0.02)
        assert p.eta == pytest.approx(TRUE.eta, rel=0.02)


def test_track_and_learn_on_the_fake(cfg, cell, model, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    tr = pipeline.track(cfg, cell, model, closed_loop_sine=False)
    assert tr.metrics["stability"]["all_stable"]
    assert np.isfinite(tr.metrics["rms_error_deg_with_load"]["alpha"])
    res = pipeline.learn_phase(cfg, cell, model, "carry", tmp_path / "carry")
    rms = res.metrics["rms_error_deg"]["alpha"]
    assert len(rms) == 5 and rms[-1] < 0.2 * rms[0]  # learning removes most of the lag
    pipeline.save_result(res, tmp_path / "carry")
    assert (tmp_path / "carry" / "metrics.json").is_file()
    assert (tmp_path / "carry" / "figures" / "convergence.png").is_file()


def test_identify_needs_data_or_a_cell(cfg) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(pipeline.UserError, match="data files or a cell"):
        pipeline.identify(cfg, None)
