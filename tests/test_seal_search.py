"""The seal search (softarm.tasks.seal_search): when it starts, its circle, freeze and ease-out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.config import ConfigError
from softarm.simconfig import load_config
from softarm.tasks.cycle_record import eject_offsets
from softarm.tasks.seal_search import SealSearch

R = 0.3479  # the arm's radius [m]
WINDOW = (20, 40)


def _run(sealed_from: int | None, radius_m: float = 0.003, beta0: float = 0.0) -> np.ndarray:
    s = SealSearch(radius_m, R, beta0, 10, WINDOW)
    out = []
    for n in range(50):
        s.observe(n, sealed_from is not None and n >= sealed_from)
        out.append(s.offset(n))
    return np.array(out)


def test_a_seal_at_the_first_touch_never_searches() -> None:
    assert np.all(_run(sealed_from=15) == 0.0)  # sealed before the top of the ramp
    s = SealSearch(0.003, R, 0.0, 10, WINDOW)
    s.observe(WINDOW[0], True)
    assert not s.searched and s.offset(WINDOW[0] + 3) == (0.0, 0.0)


def test_the_circle_has_the_lateral_radius_and_ends_with_the_window() -> None:
    off = _run(sealed_from=None)
    lateral = R * np.hypot(off[:, 0], off[:, 1])
    assert np.all(off[: WINDOW[0]] == 0.0) and np.all(off[WINDOW[1] :] == 0.0)
    full = lateral[WINDOW[0] + 3 : WINDOW[1] - 3]  # past the 3-sample rise, before the fall
    assert np.allclose(full, 0.003, rtol=1e-12)
    # one revolution every 10 samples: the directions cover the circle
    ang = np.arctan2(off[WINDOW[0] + 3 : WINDOW[0] + 13, 1], off[WINDOW[0] + 3 : WINDOW[0] + 13, 0])
    assert np.ptp(np.unwrap(ang)) == pytest.approx(2 * math.pi * 9 / 10)
    # continuous: steps no larger than the circle's chord per sample plus the envelope's rise
    steps = R * np.hypot(*np.diff(off, axis=0).T)
    assert float(np.max(steps)) <= 0.003 * (2 * math.sin(math.pi / 10) + 1.0) + 1e-12
    assert lateral[WINDOW[1] - 1] == 0.0  # eased out to the plan by the window's last sample


def test_alpha_is_scaled_by_the_pick_beta() -> None:
    beta0 = math.radians(30.0)
    off = _run(sealed_from=None, beta0=beta0)
    k = WINDOW[0] + 10  # φ = 2π: all of the offset on α
    assert R * math.cos(beta0) * off[k, 0] == pytest.approx(0.003)
    assert off[k, 1] == pytest.approx(0.0, abs=1e-15)


def test_a_measured_seal_freezes_the_offset_and_eases_it_out() -> None:
    seal = WINDOW[0] + 6
    free, held = _run(sealed_from=None), _run(sealed_from=seal)
    assert np.array_equal(held[:seal], free[:seal])  # the same search until the seal
    ratio = held[seal : seal + 3] / held[seal - 1]
    assert np.all(np.diff(ratio[:, 0]) < 0) and np.allclose(ratio[:, 0], ratio[:, 1])
    assert np.all(held[seal + 3 :] == 0.0)  # back on the plan N_e = 3 samples later


def test_no_radius_no_search_and_bad_arguments() -> None:
    assert np.all(_run(sealed_from=None, radius_m=0.0) == 0.0)
    for bad in ((-1e-3, R, 10), (3e-3, 0.0, 10), (3e-3, R, 3)):
        with pytest.raises(ValueError, match="seal search"):
            SealSearch(bad[0], bad[1], 0.0, bad[2], WINDOW)
    for key, value in (("seal_search_mm", "-1"), ("seal_search_mm", "50"), ("seal_search_s", "0")):
        with pytest.raises(ConfigError, match=key):
            load_config(None, [f"pick_and_place.{key}={value}"])


class _Log:
    def __init__(self, info: dict[str, np.ndarray]) -> None:
        self.info = info


def test_errors_are_taken_against_the_set_point_with_the_search() -> None:
    n = 5
    info = {
        "seal_search_alpha_rad": np.full(n, 0.01),
        "eject_offset_alpha_rad": np.full(n, 0.002),
    }
    assert np.allclose(eject_offsets(_Log(info), "alpha", n), 0.012)  # type: ignore[arg-type]
    assert np.all(eject_offsets(_Log(info), "beta", n) == 0.0)  # type: ignore[arg-type]
