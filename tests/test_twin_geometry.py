"""Twin with any bellows placement and any orientation: torques, volumes and gravity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.allocation import BellowsGeometry, xi
from softarm.arm_spec import ORIENTATIONS, lever_directions
from softarm.backends.base import Command
from softarm.sim.backend import SimBackend
from softarm.simconfig import load_config
from softarm.twin import pidx as P
from tests.conftest import quiet_overrides
from tests.test_twin_mechanics import IDEAL, energy_drift

ANGLES = "[0,100,230]"


def test_default_packing_is_the_paper() -> None:
    """The default twin packs the paper's levers (eqs. 6-7) and gravity along −e_x exactly."""
    p = SimBackend(load_config(overrides=quiet_overrides())).p
    assert p[P.BELLOWS_PAPER] == 1.0 and p[P.GRAV_UPRIGHT] == 1.0
    s3 = math.sqrt(3.0) / 2.0
    np.testing.assert_array_equal(p[P.LEV_A : P.LEV_A + 3], [0.0, s3, -s3])
    np.testing.assert_array_equal(p[P.LEV_B : P.LEV_B + 3], [-1.0, 0.5, 0.5])
    np.testing.assert_array_equal(p[P.GDIR : P.GDIR + 3], [-1.0, 0.0, 0.0])


def _settle(overrides: list[str], setpoints: np.ndarray, seconds: float) -> SimBackend:
    sim = SimBackend(load_config(overrides=overrides))
    sim.reset(setpoints, settle_s=0.0)
    for _ in range(round(seconds * 50)):
        sim.step(Command(setpoints))
    return sim


@pytest.mark.parametrize("dp", [(0.3, 0.0), (0.0, -0.25), (0.2, 0.15)])
def test_any_placement_static_deflection_is_eta_dp_over_k(dp: tuple[float, float]) -> None:
    """Bellows at (0°, 100°, 230°), pressures from ξ with the same placement: the static
    deflection is η Δp_i / k on each axis, with no trace of the other axis (linear twin)."""
    over = [*IDEAL, f"twin.mechanics.bellows_angles_deg={ANGLES}"]
    geo = BellowsGeometry((0.0, 100.0, 230.0))
    sim = _settle(over, np.array(xi(1.1, *dp, geo), dtype=float).reshape(3), 4.0)
    tw = sim.cfg.twin
    k = tw.joint.stiffness_base_nm_rad + tw.joint.stiffness_per_bar_nm_rad * 1.0
    eta = tw.actuation.eta_nm_per_bar
    # ζ = d / (2√(kJ)) ≈ 0.2 at 6.5 Hz: after 4 s the transient is e^{-0.2·41·4} ≈ 1e-14 of
    # the step; the remaining error is the RK4 round-off (< 1e-9 rad).
    assert sim.truth.alpha_rad == pytest.approx(eta * dp[0] / k, abs=1e-7)
    assert sim.truth.beta_rad == pytest.approx(eta * dp[1] / k, abs=1e-7)


def test_wrong_placement_couples_the_axes() -> None:
    """The same twin driven by the paper's ξ: Δp_α alone moves β by a large fraction."""
    over = [*IDEAL, f"twin.mechanics.bellows_angles_deg={ANGLES}"]
    sim = _settle(over, np.array(xi(1.1, 0.3, 0.0), dtype=float).reshape(3), 4.0)
    lev = lever_directions((0.0, 100.0, 230.0))
    torque = lev @ np.array(xi(1.1, 0.3, 0.0), dtype=float).reshape(3)  # per η [bar]
    assert abs(torque[1]) > 0.2 * abs(torque[0])  # the wrong ξ twists β
    assert sim.truth.beta_rad == pytest.approx(
        sim.truth.alpha_rad * torque[1] / torque[0], rel=1e-6
    )


def _gravity_pose(orientation: str) -> SimBackend:
    over = [*quiet_overrides(), f"twin.mechanics.orientation={orientation}"]
    return _settle(over, np.array(xi(1.05, 0.0, 0.0), dtype=float).reshape(3), 4.0)


def test_hanging_and_lying_mirror_the_upright_sag() -> None:
    """Upright: gravity sags β by β_u < 0. Hanging (ĝ = +e_x): β sags by −β_u. Lying
    (ĝ = +e_y): α sags by β_u and β stays at 0 (the equilibria map onto each other exactly; the
    pressure loops settle to the same setpoints, so the residual is the PID's steady error)."""
    up, hang, lie = (_gravity_pose(o) for o in ("upright", "hanging", "lying"))
    b_u = up.truth.beta_rad
    assert math.degrees(b_u) < -1.0 and abs(up.truth.alpha_rad) < 1e-4
    assert hang.truth.beta_rad == pytest.approx(-b_u, rel=0.01)
    assert abs(hang.truth.alpha_rad) < 1e-4
    assert lie.truth.alpha_rad == pytest.approx(b_u, rel=0.01)
    assert abs(lie.truth.beta_rad) < 1e-4


@pytest.mark.parametrize(
    ("angles", "orientation"),
    [
        ("[0,120,240]", "hanging"),
        ("[0,120,240]", "lying"),
        ("[0,120,240]", "pointing_down"),
        (ANGLES, "[0.3,-0.5,0.8]"),
        ("[10,150,260]", "upright"),
    ],
)
def test_energy_conserved_any_geometry_and_orientation(angles: str, orientation: str) -> None:
    """Damping off, constant pressures: kinetic + elastic + gravity + bellows work is constant
    (the generalised gravity term and the lever torques are conservative forces)."""
    extra = [
        "twin.effects.eta_shrink=false",  # η(q) C p is not a gradient when C p ≠ 0
        f"twin.mechanics.bellows_angles_deg={angles}",
        f"twin.mechanics.orientation={orientation}",
    ]
    drift, _ = energy_drift(extra, (0.3, 0.2))
    # as in test_energy_is_conserved_without_damping: RK4 drift is ~1e-8 relative; a wrong sign
    # or a missing component of the gravity torque changes the energy by percent
    assert drift < 1e-6


def test_orientation_presets_are_unit_vectors() -> None:
    for v in ORIENTATIONS.values():
        assert math.isclose(float(np.linalg.norm(v)), 1.0)


def test_degenerate_twin_placement_refused() -> None:
    with pytest.raises(ValueError, match=r"twin\.mechanics\.bellows_angles_deg"):
        load_config(overrides=["twin.mechanics.bellows_angles_deg=[0,90,180]"])
    with pytest.raises(ValueError, match=r"twin\.mechanics\.orientation"):
        load_config(overrides=["twin.mechanics.orientation=sideways"])
