"""Integration accuracy of the twin: the angles over a 20 s setpoint schedule against a
reference integration.

    PYTHONPATH=src python benchmarks/twin_accuracy.py [--save FILE.npz] [--against FILE.npz]

Runs one arm through :meth:`SimBackend.step` on the bench's schedule (a random
Delta-Representation setpoint every 0.5 s, :func:`softarm.bench._setpoint_schedule`) for
``--seconds`` simulated seconds, twice: at the default ``twin.substeps`` and at
``--ref-substeps`` (the reference), both with the noise and disturbances on (same seed, so the
same noise streams) and with every random effect off (``quiet``). It reports the largest
difference of the true α and β [deg] sampled at 50 Hz; ``--save`` stores the trajectories and
``--against`` compares with trajectories saved by another version of the kernel (the old
integrator), which is how a change of integrator is checked against the one it replaces.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

QUIET = [
    "twin.disturbances.enabled=false",
    "twin.effects.sensor_noise=false",
    "twin.effects.mocap_noise=false",
    "twin.effects.mocap_dropouts=false",
]


def trajectory(overrides: list[str], seconds: float, seed: int = 3) -> np.ndarray:
    """True (α, β) [deg] at every 50 Hz step of the bench schedule, shape (steps, 2)."""
    from softarm.backends.base import Command
    from softarm.bench import _setpoint_schedule
    from softarm.sim.backend import SimBackend
    from softarm.simconfig import load_config

    cfg = load_config(overrides=overrides)
    sim = SimBackend(cfg, seed=seed)
    n = round(seconds * cfg.timing.outer_rate_hz)
    sched = _setpoint_schedule(cfg, n, seed)
    sim.reset(sched[0], settle_s=0.5)
    out = np.empty((n, 2))
    for k in range(n):
        sim.step(Command(sched[k]))
        out[k] = sim.truth.alpha_rad, sim.truth.beta_rad
    return np.degrees(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--ref-substeps", type=int, default=16)
    ap.add_argument("--save", type=Path, default=None)
    ap.add_argument("--against", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    runs: dict[str, np.ndarray] = {}
    for name, extra in (("full", []), ("quiet", QUIET)):
        runs[name] = trajectory(extra, a.seconds)
        runs[name + "_ref"] = trajectory([*extra, f"twin.substeps={a.ref_substeps}"], a.seconds)
    res: dict[str, float] = {}
    for name in ("full", "quiet"):
        dev = runs[name] - runs[name + "_ref"]
        res[f"{name}_max_dev_from_ref_deg"] = float(np.max(np.abs(dev)))
        res[f"{name}_rms_dev_from_ref_deg"] = float(np.sqrt(np.mean(dev**2)))
    if a.against is not None:
        old = np.load(a.against)
        for name in ("full", "quiet", "full_ref", "quiet_ref"):
            res[f"{name}_max_dev_from_saved_deg"] = float(np.max(np.abs(runs[name] - old[name])))
    for k, v in res.items():
        print(f"{k}: {v:.3g}")
    if a.save is not None:
        np.savez(a.save, **runs)
    if a.out is not None:
        a.out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
