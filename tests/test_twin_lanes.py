"""The batch kernel on SIMD lanes gives the scalar kernel's signals to 1e-9 relative (the
arithmetic is the same operation for operation; only its sine, cosine and logarithm differ from
libm's, by at most one ulp); the generators' states and every discrete event are identical."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest

from softarm.bench import _setpoint_schedule
from softarm.sim.backend import SimBatch
from softarm.simconfig import load_config
from softarm.twin import layout as Ly
from softarm.twin import pidx as P
from softarm.twin import vmath as vm
from softarm.twin.core import advance_batch_schedule
from softarm.twin.lanes_run import advance_lanes_schedule


@nb.njit(cache=True)
def _ours(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[0, i], out[1, i] = vm.sincos(x[i])
        out[2, i] = vm.log(abs(x[i]) + 1e-300)


@pytest.mark.parametrize(("lo", "hi"), [(-1.6, 1.6), (0.0, 2 * math.pi), (-2e4, 2e4)])
def test_vmath_within_one_ulp_of_libm(lo: float, hi: float) -> None:
    x = np.random.default_rng(1).uniform(lo, hi, 200_000)
    out = np.empty((3, x.size))
    _ours(x, out)
    ref = (np.sin(x), np.cos(x), np.log(np.abs(x) + 1e-300))
    for got, want in zip(out, ref, strict=True):
        ulps = np.abs(got - want) / np.spacing(np.abs(want))
        assert ulps.max() <= 1.0
        assert np.mean(ulps == 0.0) > 0.9  # mostly the correctly rounded value itself


def test_vmath_log_of_the_uniforms() -> None:
    """The Box–Muller uniforms span [2^-54, 1): the logarithm over the whole range."""
    u = np.exp(np.random.default_rng(2).uniform(-37.4, 0.0, 200_000))
    out = np.empty((3, u.size))
    _ours(u, out)
    assert np.max(np.abs(out[2] - np.log(u)) / np.spacing(np.abs(np.log(u)))) <= 1.0


def _run(kernel: object, batch: SimBatch, sp: np.ndarray, vac: np.ndarray) -> list[np.ndarray]:
    meas = np.zeros((sp.shape[0], batch.n, Ly.NM))
    truth = np.zeros((sp.shape[0], batch.n, Ly.NT))
    args = (batch.x, batch.d, batch.pid, batch.ring, batch.rng, batch.p, batch._gains)
    kernel(*args, sp, batch.line, vac, batch.clock.ratio, 0, meas, truth)  # type: ignore[operator]
    return [meas, truth, batch.x, batch.d, batch.pid, batch.ring, batch.rng.copy()]


def _batch(overrides: list[str], n: int, steps: int, prepare: object = None) -> list[SimBatch]:
    cfg = load_config(overrides=overrides)
    sched = _setpoint_schedule(cfg, steps, 3)
    out = []
    for _ in range(2):
        b = SimBatch(cfg, n, seed=4)
        if prepare is not None:
            prepare(b)  # type: ignore[operator]
        b.reset(sched[0], settle_s=0.1)
        out.append(b)
    return out


def _same(overrides: list[str], n: int = 11, steps: int = 30, prepare: object = None,
          vac_on: bool = False) -> None:  # fmt: skip
    a, b = _batch(overrides, n, steps, prepare)
    sched = _setpoint_schedule(a.cfg, steps, 3)
    sp = np.ascontiguousarray(np.repeat(sched[:, None, :], n, axis=1))
    vac = np.zeros((steps, n))
    if vac_on:
        vac[: steps // 2] = 1.0
        vac[steps // 2 : steps // 2 + 3] = 2.0
    _agree(_run(advance_batch_schedule, a, sp, vac), _run(advance_lanes_schedule, b, sp, vac))


def _agree(old: list[np.ndarray], new: list[np.ndarray]) -> None:
    """Continuous signals within 1e-9 relative (1e-12 absolute near zero); the generators'
    states (last entry) and the discrete state's events exactly."""
    for x, y in zip(old[:-1], new[:-1], strict=True):
        np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(new[-1], old[-1])
    flags = [Ly.D_ATTACHED, Ly.D_SEALED, Ly.D_TRIPPED, Ly.D_FRAME, Ly.D_RELEASED, Ly.D_SAT]
    np.testing.assert_array_equal(new[3][:, flags], old[3][:, flags])


def test_lanes_match_scalar_kernel_default_twin() -> None:
    """Eleven arms (a full chunk and a part-filled one), noise and disturbances on."""
    _same([])


def test_lanes_match_scalar_kernel_faults_and_delay() -> None:
    """Leak, NaN sensor, stuck valve (masks in the lane loops), a transport delay line."""
    faults = (
        "[{kind: leak, value: 0.2, channel: 1},"
        " {kind: pressure_nan, channel: 2, start_s: 0.1, duration_s: 0.2},"
        " {kind: valve_saturation, channel: 0, value: 1.0, start_s: 0.2, duration_s: 0.1}]"
    )
    _same([f"twin.faults={faults}", "twin.pneumatics.line_delay_s=0.004"], n=9)


def test_lanes_match_scalar_kernel_at_the_fill_ceiling() -> None:
    """A limit of 1.5 bar that the schedule's setpoints cross: clamp and fill ceiling act."""
    a, b = _batch(["safety.max_pressure_bar=1.5"], 5, 30)
    sched = _setpoint_schedule(a.cfg, 30, 3)
    assert sched.max() > 1.6
    sp = np.ascontiguousarray(np.repeat(sched[:, None, :], 5, axis=1))
    vac = np.zeros((30, 5))
    old = _run(advance_batch_schedule, a, sp, vac)
    _agree(old, _run(advance_lanes_schedule, b, sp, vac))
    assert old[0][:, :, Ly.M_P : Ly.M_P + 3].max() > 1.5  # the chambers reached the ceiling


def test_lanes_match_scalar_kernel_other_orientation_and_effects_off() -> None:
    over = [
        "twin.mechanics.orientation=hanging",
        "twin.mechanics.bellows_angles_deg=[0, 100, 230]",
        "twin.effects.axial=false",
        "twin.effects.flex_mode=false",
        "twin.effects.sensor_noise=false",
    ]
    _same(over, n=5)


def test_lanes_match_scalar_kernel_gripper_paths() -> None:
    """Objects on the tray under vacuum and eject commands, a mounted load on some arms."""

    def prepare(b: SimBatch) -> None:
        for i, arm in enumerate(b._arms):
            if i % 2:
                arm.place_object(True)
            else:
                arm.mount_load(0.1)

    _same([], n=6, prepare=prepare, vac_on=True)


def test_lanes_fall_back_when_a_chunk_mixes_substeps() -> None:
    a, b = _batch([], 4, 10)
    for batch in (a, b):
        batch.p[1, P.NSUB] = 2.0
    sched = _setpoint_schedule(a.cfg, 10, 3)
    sp = np.ascontiguousarray(np.repeat(sched[:, None, :], 4, axis=1))
    vac = np.zeros((10, 4))
    _agree(_run(advance_batch_schedule, a, sp, vac), _run(advance_lanes_schedule, b, sp, vac))
