"""Suction cup: seal on axial contact, vacuum build-up, lift, ejection, tray collision."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.allocation import xi
from softarm.backends.base import Command, Vacuum
from softarm.sim.backend import SimBackend
from softarm.simconfig import load_config
from tests.conftest import quiet_overrides

FACING = [
    *quiet_overrides(),
    "twin.effects.gravity=false",
    "twin.scene.pick_alpha_deg=0",
    "twin.scene.pick_beta_deg=0",
]


def _approach(sim: SimBackend, pbar: float, steps: int, vac: Vacuum) -> list[float]:
    out = []
    for _ in range(steps):
        sim.step(Command(np.array(xi(pbar, 0.0, 0.0)).reshape(3), vac))
        out.append(sim.truth.vacuum_bar)
    return out


def test_no_contact_no_seal() -> None:
    sim = SimBackend(load_config(overrides=FACING))
    sim.place_object()
    sim.reset(np.array(xi(1.0, 0, 0)).reshape(3), settle_s=0.5)
    assert sim.truth.radius_m < 0.351  # R0 = 347.9 mm at p̄ = 1.0: the cup is short of the face
    _approach(sim, 1.0, 25, Vacuum.ON)
    assert not sim.truth.sealed and not sim.truth.attached
    # unsealed cup: only the open-cup vacuum (-0.05 bar)
    assert sim.truth.vacuum_bar == pytest.approx(-0.05, abs=1e-3)


def test_axial_approach_seals_and_vacuum_builds_exponentially() -> None:
    cfg = load_config(overrides=FACING)
    sim = SimBackend(cfg)
    sim.place_object()
    sim.reset(np.array(xi(1.2, 0, 0)).reshape(3), settle_s=1.0)  # R ≈ 353.9 mm > 351 mm face
    assert sim.truth.radius_m > cfg.twin.scene.object_face_radius_m
    vac = _approach(sim, 1.2, 10, Vacuum.ON)
    from softarm.twin import layout as Ly

    seal_tick = int(sim.d[Ly.D_SEAL_TICK])
    assert 0 < seal_tick <= 20  # sealed within the first outer step
    # after the seal: p_v(t) = p_vac + (p_v0 - p_vac) exp(-(t - t_s)/τ)
    g = cfg.twin.gripper
    t = 0.02 * np.arange(1, 11)
    pv0 = -0.0  # the cup starts at ambient; the first tick before the seal changes it by < 1 %
    expected = g.vacuum_bar + (pv0 - g.vacuum_bar) * np.exp(
        -(t - seal_tick * 1e-3) / g.vacuum_tau_s
    )
    # tolerance: the pre-seal tick(s) at the open-cup target shift the start by < 0.01 bar
    np.testing.assert_allclose(vac, expected, atol=0.01)
    assert sim.truth.attached  # holding force exceeded 3 m g: the object lifted
    assert sim.truth.load_kg == pytest.approx(cfg.twin.scene.object_mass_kg)


def test_ejection_releases_fast_passive_release_slow() -> None:
    times = {}
    for vac in (Vacuum.EJECT, Vacuum.OFF):
        sim = SimBackend(load_config(overrides=FACING))
        sim.place_object()
        sim.reset(np.array(xi(1.2, 0, 0)).reshape(3), settle_s=1.0)
        _approach(sim, 1.2, 15, Vacuum.ON)
        assert sim.truth.attached
        for k in range(100):
            sim.step(Command(np.array(xi(1.2, 0, 0)).reshape(3), vac))
            if not sim.truth.attached:
                times[vac] = (k + 1) * 0.02
                break
        assert sim.release_state is not None
    # ejection: purge τ = 3 ms -> release within one step; passive: τ = 0.3 s -> ~0.7 s
    assert times[Vacuum.EJECT] <= 0.02
    assert times[Vacuum.OFF] > 10 * times[Vacuum.EJECT]


def test_moving_sideways_in_the_slot_hits_the_tray_rim() -> None:
    """Carrying the object out of its pocket without lifting β above the rim collides."""
    cfg = load_config(overrides=[*quiet_overrides(), "twin.scene.pick_beta_deg=0"])
    sim = SimBackend(cfg)
    sim.place_object()
    a0 = math.radians(cfg.twin.scene.pick_alpha_deg)
    sp0 = np.array(xi(1.2, 10 * a0 / 10, 0.1)).reshape(3)
    sim.reset(sp0, settle_s=0.0)
    # put the arm on the object and lift it with the vacuum, then sweep α at constant β
    from softarm.twin import layout as Ly

    sim.x[Ly.X_ALPHA] = a0
    sim.x[Ly.X_R] = 0.006
    sim.d[Ly.D_SEALED] = 1.0
    sim.x[Ly.X_PVAC] = -0.6e5
    sim.step(Command(sp0, Vacuum.ON))
    assert sim.truth.attached
    sim.x[Ly.X_ALPHA] = a0 + math.radians(cfg.twin.scene.tray_slot_halfwidth_deg + 1.0)
    sim.x[Ly.X_BETA] = math.radians(cfg.twin.scene.pick_beta_deg)
    sim.step(Command(sp0, Vacuum.ON))
    assert sim.truth.collision
