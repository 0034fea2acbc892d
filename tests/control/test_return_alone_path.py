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
