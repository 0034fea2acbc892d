"""The ejection's measured landing residual: the landing from a measured tip state, the
residual's kernel fit over the believed mass, and the release pose that moves against it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.tasks.eject_landing import (
    LandingResidual,
    fit_landing_residual,
    landing_residual,
    load_landing_residual,
    write_landing_residual,
)
from softarm.tasks.eject_schedule import (
    EjectModel,
    eject_offset,
    landing_offset,
    measured_landing_offset,
)

EM = EjectModel(0.02, 0.25, 0.08, 0.01, 4.0, 0.3479, 9.81, 30.0, 0.0)
PLACE = (math.radians(30.0), 0.0)
DT = 0.02


def test_a_measured_state_at_rest_at_the_planned_pose_is_the_model_landing() -> None:
    for m, (da, db) in ((0.1, (0.01, -0.05)), (0.3, (0.0, 0.0))):
        th = (PLACE[0] + da, PLACE[1] + db)
        assert measured_landing_offset(EM, m, th, (0.0, 0.0), 0.02) == pytest.approx(
            landing_offset(EM, m, da, db, 0.02), abs=1e-12
        )
        frames = [th, th, th]  # at rest: zero rate from the backward difference
        assert landing_residual(EM, m, (da, db), frames, DT) == pytest.approx((0, 0), abs=1e-12)


def test_a_swing_through_the_place_pose_moves_the_landing_by_its_tip_velocity() -> None:
    # α rising at w through the place pose: the tip moves along ∂n/∂α = (0, −cos α, −sin α)·R0
    # at β = 0; over the flight time t* the landing moves by that velocity times t*, the
    # frames' backward difference is exact for a uniform swing
    w, m = 0.8, 0.35
    frames = [(PLACE[0] - (2 - k) * w * DT, 0.0) for k in range(3)]
    ry, rz = landing_residual(EM, m, (0.0, 0.0), frames, DT)  # type: ignore[misc]
    v0 = 0.02 / m  # radial Δv; at β = 0 no vertical part: t* = sqrt(2 h / g)
    t_star = math.sqrt(2 * EM.box_drop_m / EM.gravity_m_s2)
    assert ry == pytest.approx(-EM.radius_m * math.cos(PLACE[0]) * w * t_star, rel=1e-9)
    assert rz == pytest.approx(-EM.radius_m * math.sin(PLACE[0]) * w * t_star, rel=1e-9)
    assert ry < -0.02  # a 0.8 rad/s swing alone takes 20 mm of the 30 mm allowance
    assert v0 * t_star < abs(ry)  # more than the object's own Δv carries it
    assert landing_residual(EM, m, (0.0, 0.0), [frames[0], (math.nan, 0.0), frames[2]], DT) is None


def _knee(m: float) -> tuple[float, float]:
    """A residual like the one measured on the twin (flat for light objects, falling past a
    knee at 0.2 kg) [m]."""
    return 0.009 - 0.2 * max(m - 0.2, 0.0), 0.003 - 0.1 * max(m - 0.2, 0.0)


def test_kernel_fit_follows_a_knee_and_does_not_extrapolate() -> None:
    rng = np.random.default_rng(3)
    ms = rng.uniform(0.05, 0.37, 16)
    noise = 0.002  # per-iteration scatter [m]
    samples = [(m, *(v + noise * rng.standard_normal() for v in _knee(m))) for m in ms]
    fit = fit_landing_residual(samples, (0.05, 0.35))
    assert fit is not None and fit.bandwidth_kg == pytest.approx(0.0375)
    # within 3 mm (noise 2 mm over ≈ 3-4 samples a bandwidth, plus the kernel's smoothing of
    # the knee) at the light and the heavy end, and the heavy end is the one that lands short
    for q in (0.08, 0.15, 0.3, 0.34):
        got = fit(q)
        assert got[0] == pytest.approx(_knee(q)[0], abs=0.003)
        assert got[1] == pytest.approx(_knee(q)[1], abs=0.003)
    assert fit(0.34)[0] < fit(0.1)[0] - 0.02
    assert fit(0.6) == fit(float(ms.max()))  # clamped to the measured masses
    assert fit(0.0) == fit(float(ms.min()))


def test_one_cluster_gives_its_mean_and_too_few_samples_give_none() -> None:
    samples = [
        (0.35 + d, 0.004 + e, -0.002) for d, e in ((-0.01, 0.001), (0.0, 0.0), (0.01, -0.001))
    ]
    fit = fit_landing_residual(samples, (0.05, 0.35))
    assert fit is not None
    assert fit(0.35) == pytest.approx((0.004, -0.002), abs=2e-4)
    assert fit_landing_residual(samples[:2], (0.05, 0.35)) is None
    assert fit_landing_residual([(math.nan, 0.0, 0.0)] * 5, (0.05, 0.35)) is None


def test_residual_is_fitted_on_the_last_half_and_stored(tmp_path) -> None:  # type: ignore[no-untyped-def]
    def rec(i: int, m: float, r: float, failed: bool = False) -> dict:  # type: ignore[type-arg]
        measured = {"deviation": "missed_pick" if failed else None}
        return {"iteration": i, "measured": measured,
                "mass": {"estimate_at_eject_kg": m, "eject_residual_m": [r, 0.0]}}  # fmt: skip

    # the first half (an earlier correction) lands elsewhere; a failed cycle is not used
    recs = [rec(i, 0.3, 0.05) for i in range(4)]
    recs += [rec(4 + i, 0.3, -0.02) for i in range(3)] + [rec(7, 0.3, 0.09, failed=True)]
    fit = write_landing_residual(tmp_path, recs, (0.05, 0.35))
    assert fit is not None and fit(0.3)[0] == pytest.approx(-0.02)
    assert load_landing_residual(tmp_path) == fit
    assert load_landing_residual(tmp_path / "none") is None


def test_release_pose_moves_against_a_heavy_object_s_measured_residual() -> None:
    m = 0.35
    assert eject_offset(EM, m) == (0.0, 0.0)  # the model alone keeps the nominal pose
    res = (-0.027, -0.015)  # the residual measured at 0.33-0.36 kg on the source-range cell
    da, db = eject_offset(EM, m, residual_m=res)
    assert da < 0  # back along α, against the swing that carries it past the centre
    impulses = [0.02 * (1 + s * 0.25) for s in (-1.5, 0.0, 1.5)]
    worst = max(
        max(abs(y + res[0]), abs(z + res[1]))
        for y, z in (landing_offset(EM, m, da, db, i) for i in impulses)
    )
    assert worst <= EM.target_m
    y0, z0 = landing_offset(EM, m, 0.0, 0.0, 0.02)
    assert max(abs(y0 + res[0]), abs(z0 + res[1])) > EM.target_m  # the nominal pose is not


def test_mass_uncertainty_widens_the_impulse_spread() -> None:
    # Δv = I/m: a σ of 40 % of a light object's mass is a larger spread than the ejector's own
    # 25 %; the pose chosen for it keeps the wider spread within the target too
    m, sigma = 0.15, 0.06
    da, db = eject_offset(EM, m, sigma_kg=sigma)
    rel = math.hypot(0.25, sigma / m)
    for s in (-1.5, 0.0, 1.5):
        y, z = landing_offset(EM, m, da, db, 0.02 * (1 + s * rel))
        assert max(abs(y), abs(z)) <= EM.target_m + 1e-9
    assert (da, db) != eject_offset(EM, m)


def test_landing_residual_type() -> None:
    fit = LandingResidual((0.1, 0.2, 0.3), (0.0, 0.0, -0.02), (0.0, 0.0, 0.0), 0.04)
    y, z = fit(0.3)
    assert isinstance(y, float) and y < -0.01 and z == pytest.approx(0.0)


def test_policy_logs_the_residual_at_the_release_and_moves_the_pose_by_the_stored_one() -> None:
    # a known 0.35 kg object held through the cycle, the tip measured at the place pose and
    # swinging at 0.8 rad/s in α over E−2…E: the residual is logged at E only and is the
    # swing's (previous test); with a stored residual the pose decided at the carry's start moves
    from softarm.backends.base import Measurement
    from softarm.config import PickAndPlace
    from softarm.control.feedback import FeedbackConfig
    from softarm.tasks import cycle as cy
    from softarm.tasks.grip_policy import GripScheduledPolicy
    from tests.test_pick_place_trials import _model

    c = cy.build_cycle(PickAndPlace(), 0.35, (1.0, 1.2), dt_s=DT)
    t = c.trajectory
    e = t.phase("E").start
    w = 0.8

    def run(residual: LandingResidual | None) -> tuple[GripScheduledPolicy, list[dict]]:  # type: ignore[type-arg]
        pol = GripScheduledPolicy(
            _model(), FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0), t, None, c.vacuum, 3.0,
            load_kg=0.35, release_start=e, grip_on_bar=-0.2, grip_off_bar=-0.1, ramp_steps=5,
            eject=EM, eject_residual=residual,
        )  # fmt: skip
        infos = []
        for k in range(e + 2):
            a = PLACE[0] + (k - e) * w * DT if k >= e - 2 else PLACE[0]
            m = Measurement(k * 20, k * DT, k, k * DT, a, 0.0, True, vacuum_bar=-0.6)
            infos.append(pol.command(k, k * DT, m)[1])
        return pol, infos

    pol, infos = run(None)
    ry = [i["eject_residual_y_m"] for i in infos]
    assert all(math.isnan(v) for v in ry[:e] + ry[e + 1 :])
    t_star = math.sqrt(2 * EM.box_drop_m / EM.gravity_m_s2)
    assert ry[e] == pytest.approx(-EM.radius_m * math.cos(PLACE[0]) * w * t_star, rel=1e-6)
    assert pol.offset == (0.0, 0.0)  # the model alone keeps the nominal pose at 0.35 kg
    stored = LandingResidual(
        (0.3, 0.35, 0.4), (ry[e],) * 3, (infos[e]["eject_residual_z_m"],) * 3, 0.04
    )
    pol2, _ = run(stored)
    assert pol2.offset[0] < 0.0  # moved back along α against the swing
    assert pol2.offset == eject_offset(EM, 0.35, residual_m=stored(0.35))
