"""Error weights raised where the set point moves fastest (softarm.tasks.speed_weights)."""

from __future__ import annotations

import numpy as np
import pytest

from softarm.config import Learning
from softarm.tasks.speed_weights import speed_weights

DT = 0.02


def _return_like(n: int = 120) -> np.ndarray:
    """+30° → −30° min-jerk in 15 samples from sample 50, at rest elsewhere [rad]."""
    x = np.clip((np.arange(n) - 50) / 15.0, 0.0, 1.0)
    return np.radians(30.0) * (1.0 - 2.0 * (10 * x**3 - 15 * x**4 + 6 * x**5))


def test_off_by_default():
    assert speed_weights([_return_like()], DT, Learning()) is None


@pytest.mark.parametrize("power", [2.0, 4.0])
def test_peak_where_fastest_and_plain_at_rest(power):
    s = Learning(w_e=2.0, w_e_speed_emphasis=10.0, w_e_speed_power=power)
    a, b = _return_like(), np.zeros(120)
    w = speed_weights([a, b], DT, s)
    assert w is not None and w.shape == (120,)
    v = np.abs(np.gradient(a, DT))
    assert np.argmax(w) == np.argmax(v)
    assert w.max() == pytest.approx(2.0 * 10.0)
    np.testing.assert_array_equal(w[v == 0], 2.0)  # at rest: the scalar w_e
    assert np.all(w >= 2.0)
    half = np.flatnonzero(v >= 0.5 * v.max())  # half the peak speed: 1 + 9 · 0.5^q
    assert np.all(w[half] >= 2.0 * (1 + 9 * 0.5**power) - 1e-12)


def test_settings_range():
    with pytest.raises(ValueError, match="w_e_speed_emphasis"):
        Learning(w_e_speed_emphasis=0.5)
