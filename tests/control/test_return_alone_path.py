"""The return learnt alone with ``stiffness_path_bar``'s return coefficient: a min-jerk hat."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.control import trajectories as tr
from softarm.control.stiffness_path import return_alone


def _ret() -> tr.Trajectory:
    return tr.return_move(duration_s=0.3, hold_before_s=0.1, hold_after_s=0.2, pbar_bar=1.0,
                          dt_s=0.02)  # fmt: skip


def test_hat_rises_to_the_coefficient_mid_return_and_closes_at_its_end() -> None:
    t = _ret()
    out = return_alone(t, 0.2, (1.0, 1.2))
    ph = t.phase("return")
    off = np.asarray(out.pbar_bar) - np.asarray(t.pbar_bar)
    assert off[: ph.start].max() == 0.0 and off[ph.stop :].max() == 0.0  # p̄ as planned outside
    assert off.max() == pytest.approx(0.2) and off.min() >= 0.0
    assert int(np.argmax(off)) == (ph.start - 1 + ph.stop - 1) // 2
    # min-jerk's peak slope 1.875/n over the shorter half (n samples) bounds the p̄ rate
    ka, kb, kc = ph.start - 1, (ph.start - 1 + ph.stop - 1) // 2, ph.stop - 1
    assert np.max(np.abs(np.diff(off))) <= 0.2 * 1.875 / min(kb - ka, kc - kb) + 1e-9
    assert return_alone(t, 0.0, (1.0, 1.2)) is t


def test_a_hat_beyond_the_identified_range_is_refused_by_name() -> None:
    with pytest.raises(tr.TrajectoryError, match="return_bar"):
        return_alone(_ret(), 0.3, (1.0, 1.2))


def test_rise_hold_stays_up_through_the_return_and_falls_over_the_hold() -> None:
    t = _ret()
    ph = t.phase("return")
    ka, kb, kc = ph.start - 1, (ph.start - 1 + ph.stop - 1) // 2, ph.stop - 1
    fall = 8
    out = return_alone(t, 0.2, (1.0, 1.2), "rise_hold", fall_samples=fall)
    off = np.asarray(out.pbar_bar) - np.asarray(t.pbar_bar)
    assert off[: ka + 1].max() == 0.0 and off.min() >= 0.0
    assert np.all(off[kb : kc + 1] == pytest.approx(0.2))  # held from the middle to the end
    assert off[kc + fall] == pytest.approx(0.0, abs=1e-15) and off[kc + fall :].max() < 1e-15
    assert np.all(np.diff(off[kc : kc + fall + 1]) <= 1e-15)  # the fall is monotone …
    assert np.max(-np.diff(off)) == pytest.approx(0.2 * 1.875 / fall, rel=0.05)  # … and slow
    # the rise is the hat's
    hat = np.asarray(return_alone(t, 0.2, (1.0, 1.2)).pbar_bar) - np.asarray(t.pbar_bar)
    assert np.array_equal(off[: kb + 1], hat[: kb + 1])


def test_rise_hold_without_a_fall_is_the_hat_and_a_bad_shape_is_named() -> None:
    t = _ret()
    hat = return_alone(t, 0.2, (1.0, 1.2))
    same = return_alone(t, 0.2, (1.0, 1.2), "rise_hold", fall_samples=0)
    assert np.array_equal(np.asarray(hat.pbar_bar), np.asarray(same.pbar_bar))
    with pytest.raises(ValueError, match="return_shape"):
        return_alone(t, 0.2, (1.0, 1.2), "ramp")
