"""The learning's nominal system and certificate use the model's transport delay in samples."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from softarm.config import load_stack_config as load_config
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.tasks import learning as lrn
from softarm.tasks import track_experiment as te

WHOLE = ["learning.certificate_latency=whole_sample"]  # the whole-sample latency set


def _model(tau: float, std: float = 0.0, pbar=(0.2, 0.4)) -> LPVModel:
    ax = AxisModel(
        eta=ParamPolynomial((8.0,)),
        T=ParamPolynomial((0.004,)),
        d=ParamPolynomial((0.15,)),
        k=ParamPolynomial((1.0, 9.0)),
    )
    m = LPVModel(0.2, 0.3479, pbar, ax, ax)
    return replace(m, transport_delay_s=tau, transport_delay_std_s=std)


@pytest.mark.parametrize("tau", [0.0, 0.1, 0.3])
def test_nominal_system_has_the_delay_in_samples(tau: float) -> None:
    """D = round(τ · 50 Hz) leading zero Markov parameters after the lifting's one-sample shift
    (the closed loop has D + 1 samples of pure delay before the first non-zero response)."""
    cfg = load_config()
    m = _model(tau)
    fb = te.feedback_config(cfg, m)
    d = round(tau * 50)
    cl = lrn.nominal_systems(m, fb)["alpha"]
    h = lrn.lifted_matrix(cl, 40)[:, 0]
    assert np.all(h[:d] == 0.0) and abs(h[d]) > 1e-6


def test_certificate_covers_the_delay_uncertainty() -> None:
    """σ_τ = 25 ms at 50 Hz: ±⌈2σ/dt⌉ = ±3 samples around D = 15, and one more (latency)."""
    cfg = load_config(overrides=WHOLE)
    m = _model(0.3, std=0.025)
    fb = te.feedback_config(cfg, m)
    plants = lrn.certificate_plants(m, fb, "alpha", cfg.learning)
    delays = {int(x) for lab in plants for x in re.findall(r"delay=(\d+)", lab)}
    assert delays == set(range(12, 20))
    assert "p=0.300bar" in " ".join(plants)  # the grid and the uncertainty points follow the model
    assert all(re.search(r"p=(1\.\d+)bar", lab) is None for lab in plants)


def test_no_delay_is_the_previous_set() -> None:
    cfg = load_config(overrides=WHOLE)
    m = _model(0.0, pbar=(1.0, 1.2))
    plants = lrn.certificate_plants(m, te.feedback_config(cfg, m), "alpha", cfg.learning)
    assert {int(x) for lab in plants for x in re.findall(r"delay=(\d+)", lab)} == {0, 1}


def test_a_fixed_point_beyond_the_clamp_is_not_certified() -> None:
    """ρ < 1 but the converged correction max |u*| exceeds the driver's clamp: learning would
    stall at the bound (the 0.1 s arm at a 2 rad/s crossover did, at 5° instead of 0.2°), so
    the summary says so and names the size."""
    from softarm.ilc.certificate import Certificate, PlantCertificate

    u = np.radians(np.array([10.0, -75.0, 20.0]))
    e = np.zeros(3)
    certs = {
        a: Certificate((PlantCertificate("nominal", 0.5, 0.6, 0.6, u, e),))
        for a in ("alpha", "beta")
    }
    s = lrn.certificate_summary(certs, "nominal", 60.0)
    assert s["converges"] and not s["within_correction_bound"]
    assert s["predicted_max_correction_deg"]["alpha"] == pytest.approx(75.0)
    assert lrn.certificate_summary(certs, "nominal", 80.0)["within_correction_bound"]


def test_built_in_moves_follow_the_model_range() -> None:
    """An arm identified at 0.2–0.4 bar: the built-in carry and return run at 0.2 bar and pass
    the checks (the builders no longer assume 1.0–1.2 bar); p̄ above the model's range is
    refused naming the limit."""
    from softarm.control import trajectories as tr

    cfg = load_config(overrides=["arm.pbar_range_bar=[0.2, 0.4]"])
    m = _model(0.0)
    for spec in ("carry", "return"):
        traj = te.build_trajectory(spec, 0.2, m, cfg)
        assert np.all(traj.pbar_bar == 0.2)
    high = tr.carry(pbar_bar=1.1, dt_s=cfg.timing.outer_dt_s)
    with pytest.raises(tr.TrajectoryError, match=r"pbar_bar = 1.1 outside \[0.2, 0.4\] bar"):
        tr.check_trajectory(high, m, te.limits(cfg))


def test_an_arm_range_alone_moves_the_experiments_p_bar() -> None:
    """``arm.pbar_range_bar`` alone is a valid configuration: the Lissajous and hold-out p̄
    follow it (a quarter and 0.35 into the range), the paper's values are unchanged, stated
    values win."""
    cfg = load_config(overrides=["arm.pbar_range_bar=[0.2, 0.4]"])
    assert cfg.experiments.lissajous.pbar_bar == pytest.approx(0.25)
    assert cfg.experiments.identification.holdout_pbar_bar == pytest.approx(0.27)
    paper = load_config(overrides=["arm.pbar_range_bar=[1.0, 1.2]"])
    assert paper.experiments.lissajous.pbar_bar == pytest.approx(1.05)
    assert paper.experiments.identification.holdout_pbar_bar == pytest.approx(1.07)
    off = load_config(
        overrides=[
            "arm.pbar_range_bar=[0.2, 0.4]",
            "experiments.identification.holdout_pbar_bar=null",
        ]
    )
    assert off.experiments.identification.holdout_pbar_bar is None


def test_no_delay_with_a_std_adds_no_delay_plants() -> None:
    """A model without delay but with a std (e.g. written by hand) keeps the set {0, 1}: the
    default twin's learning weights do not converge with 2 samples (ρ ≈ 1.2 in joint learning)."""
    cfg = load_config(overrides=WHOLE)
    m = _model(0.0, std=0.002, pbar=(1.0, 1.2))
    plants = lrn.certificate_plants(m, te.feedback_config(cfg, m), "alpha", cfg.learning)
    assert {int(x) for lab in plants for x in re.findall(r"delay=(\d+)", lab)} == {0, 1}
