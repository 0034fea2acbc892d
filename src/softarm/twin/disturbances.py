"""Per-trial non-repetitive disturbances, drawn from a seeded generator (twin.md table).

Each trial ``j`` of a run with seed ``s`` draws from ``numpy.random.SeedSequence([s, j])``, so a
trial is reproducible on its own and independent of how many trials ran before it. The object of
the trial (its mass, from ``twin.scene``: fixed, a uniform range or a list of object types) is
drawn from its own stream ``SeedSequence([s, j, OBJECT_STREAM])``, so configuring a distribution
leaves every other draw of the trial unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softarm.twin import pidx as P
from softarm.twin.packing import BAR
from softarm.twin.params import Scene, TwinParams

OBJECT_STREAM = 0x0B1EC7  # third entropy word of the object draw's SeedSequence


@dataclass(frozen=True)
class TrialDisturbance:
    """The draws of one trial (relative factors are 1 when disturbances are off)."""

    load_mass_factor: float = 1.0
    object_offset_m: tuple[float, float] = (0.0, 0.0)
    vacuum_tau_factor: float = 1.0
    eject_factor: float = 1.0
    ripple_bar: float = 0.0
    ripple_phase: float = 0.0
    eta_factor: float = 1.0
    rng_seed: int = 0
    object_mass_kg: float | None = None
    object_name: str = ""


def draw_object(scene: Scene, seed: int, trial: int) -> tuple[float, str]:
    """The object of trial ``trial``: (base mass [kg], name) from ``scene``.

    ``object_types`` (each equally likely) take precedence over ``object_mass_range_kg``
    (uniform on [lo, hi]), which takes precedence over the fixed ``object_mass_kg``. The base
    mass is later multiplied by the trial's ``load_mass_factor``.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, trial, OBJECT_STREAM]))
    if scene.object_types:
        t = scene.object_types[int(rng.integers(len(scene.object_types)))]
        return float(t.mass_kg), t.name
    if scene.object_mass_range_kg is not None:
        lo, hi = scene.object_mass_range_kg
        return float(rng.uniform(lo, hi)), "uniform"
    return float(scene.object_mass_kg), "fixed"


def draw(params: TwinParams, seed: int, trial: int) -> TrialDisturbance:
    """Draw the disturbances of trial ``trial`` of a run seeded with ``seed``."""
    ss = np.random.SeedSequence([seed, trial])
    rng = np.random.default_rng(ss)
    rng_seed = int(ss.generate_state(1, dtype=np.uint64)[0]) | 1
    dist = params.disturbances
    mass, name = draw_object(params.scene, seed, trial)
    if not dist.enabled:
        return TrialDisturbance(rng_seed=rng_seed, object_mass_kg=mass, object_name=name)
    return TrialDisturbance(
        load_mass_factor=float(max(0.5, 1.0 + dist.load_mass_rel * rng.standard_normal())),
        object_offset_m=(
            float(dist.object_position_m * rng.standard_normal()),
            float(dist.object_position_m * rng.standard_normal()),
        ),
        vacuum_tau_factor=float(max(0.3, 1.0 + dist.vacuum_timing_rel * rng.standard_normal())),
        eject_factor=float(max(0.1, 1.0 + dist.eject_strength_rel * rng.standard_normal())),
        ripple_bar=float(dist.supply_ripple_bar * rng.uniform(0.5, 1.0)),
        ripple_phase=float(rng.uniform(0, 2 * math.pi)),
        eta_factor=float(1.0 + dist.gain_drift_rel * rng.standard_normal()),
        rng_seed=rng_seed,
        object_mass_kg=mass,
        object_name=name,
    )


def apply(
    packed: NDArray[np.float64], params: TwinParams, draw_: TrialDisturbance
) -> NDArray[np.float64]:
    """Return a copy of the packed parameters with the trial's disturbances applied."""
    v = packed.copy()
    r = params.scene.object_face_radius_m
    base = params.scene.object_mass_kg if draw_.object_mass_kg is None else draw_.object_mass_kg
    v[P.OBJ_MASS] = base * draw_.load_mass_factor
    v[P.OBJ_A] += draw_.object_offset_m[0] / r
    v[P.OBJ_B] += draw_.object_offset_m[1] / r
    v[P.VAC_TAU_FACTOR] = draw_.vacuum_tau_factor
    v[P.EJ_FACTOR] = draw_.eject_factor
    v[P.RIPPLE_AMP] = draw_.ripple_bar * BAR
    v[P.RIPPLE_PH] = draw_.ripple_phase
    v[P.ETA_FACTOR] = draw_.eta_factor
    return v
