"""The virtual valve board reads the twin every capture period, the in-process runner once per
outer period: the twin's noise realisation must not depend on that (issue #15, link trial 13)."""

from __future__ import annotations

import numpy as np

from softarm.backends.base import Command, Vacuum
from softarm.sim.backend import OUTPUT_DRAWS, rewind_noise
from softarm.sim.board import board_config
from softarm.sim.cell import TwinCell
from softarm.simconfig import load_config
from softarm.twin.core import rand_u01


def test_rewind_noise_inverts_the_xorshift_stream() -> None:
    rng = np.array([0x9E3779B97F4A7C15], dtype=np.uint64)
    states = [int(rng[0])]
    for _ in range(40):
        rand_u01(rng)
        states.append(int(rng[0]))
    for back in (1, OUTPUT_DRAWS, 40):
        assert rewind_noise(states[-1], back) == states[-1 - back]


def _pair(seed: int = 3, trial: int = 11) -> tuple[object, object]:
    cfg = load_config()
    whole = TwinCell(cfg, seed).backend(with_object=True)
    chunked = TwinCell(board_config(cfg), seed).backend(with_object=True)
    sp = np.array([1.0, 1.1, 0.9])
    for b in (whole, chunked):
        b.reset(sp, 0.5, trial=trial, keep_state=True)  # type: ignore[attr-defined]
    return whole, chunked


def _commands(n: int) -> list[Command]:
    rng = np.random.default_rng(5)
    vac = [Vacuum.OFF] * (n // 2) + [Vacuum.ON] * (n - n // 2)
    return [Command(np.array([1.0, 1.1, 0.9]) + rng.normal(0, 0.3, 3), v) for v in vac]


def test_an_arm_read_every_capture_period_keeps_the_in_process_realisation() -> None:
    whole, chunked = _pair()
    per = whole.clock.ratio // chunked.clock.ratio  # type: ignore[attr-defined]
    assert per > 1
    for cmd in _commands(30):
        mw = whole.step(cmd)  # type: ignore[attr-defined]
        for k in range(per):
            mc = chunked.step(cmd, fresh_sample=k == per - 1)  # type: ignore[attr-defined]
        assert mc.tick == mw.tick and mc.frame == mw.frame
        assert mc.alpha_rad == mw.alpha_rad and mc.beta_rad == mw.beta_rad  # bit for bit
        assert np.array_equal(mc.p_bar, mw.p_bar)
    assert np.array_equal(chunked.x, whole.x)  # type: ignore[attr-defined]


def test_without_the_rewind_the_realisations_differ() -> None:
    """The check above can fail: drawing a fresh sample at every read shifts the stream."""
    whole, chunked = _pair()
    per = whole.clock.ratio // chunked.clock.ratio  # type: ignore[attr-defined]
    for cmd in _commands(5):
        mw = whole.step(cmd)  # type: ignore[attr-defined]
        for _ in range(per):
            mc = chunked.step(cmd)  # type: ignore[attr-defined]
    assert mc.alpha_rad != mw.alpha_rad or not np.array_equal(mc.p_bar, mw.p_bar)


def test_the_intermediate_report_is_the_sample_the_loops_read_next() -> None:
    """With the rewind, a report inside a period carries the pressure sample the loops read at
    the next tick (the same noise numbers), as a real board reports its loops' samples."""
    from softarm.twin import layout as Ly

    _, chunked = _pair()
    chunked.record_ticks = True  # type: ignore[attr-defined]
    cmd = Command(np.array([1.2, 1.0, 1.1]))
    for fresh, same in ((False, True), (True, False)):
        report = chunked.step(cmd, fresh_sample=fresh)  # type: ignore[attr-defined]
        chunked.step(cmd)  # type: ignore[attr-defined]
        first_tick = chunked.tick_log[-1][0, Ly.L_PMEAS : Ly.L_PMEAS + 3]  # type: ignore[attr-defined]
        assert np.array_equal(report.p_bar, first_tick) is same
