"""Success judgement: ballistic landing against the closed form, causes in order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.twin import layout as Ly
from softarm.twin.params import TwinParams
from softarm.twin.scene import box_centre, judge, landing_point


def test_landing_point_closed_form() -> None:
    g = 9.81
    pos = np.array([0.1, 0.0, 0.3])
    # dropped from rest 0.1 m above the plane: t = sqrt(2 h / g), no horizontal motion
    land = landing_point(pos, np.zeros(3), 0.0, g)
    assert land is not None and land[1] == 0.0 and land[2] == pytest.approx(0.3)
    # thrown up at 1 m/s with 0.5 m/s sideways: t solves 0.1 + t - g t²/2 = 0
    t = (1 + math.sqrt(1 + 2 * g * 0.1)) / g
    land = landing_point(pos, np.array([1.0, 0.5, 0.0]), 0.0, g)
    assert land is not None and land[1] == pytest.approx(0.5 * t, rel=1e-12)
    # a plane above an object moving down never reached
    assert landing_point(pos, np.array([-1.0, 0, 0]), 0.5, g) is None


def _released(params: TwinParams, offset: tuple[float, float], vel: tuple[float, float, float]):
    d = np.zeros(Ly.ND)
    c = box_centre(params)
    d[Ly.D_RELEASED] = 1.0
    d[Ly.D_REL_POS : Ly.D_REL_POS + 3] = [
        c[0] + params.scene.box_drop_m,
        c[1] + offset[0],
        c[2] + offset[1],
    ]
    d[Ly.D_REL_VEL : Ly.D_REL_VEL + 3] = vel
    return d


def test_judge_causes() -> None:
    p = TwinParams()
    assert judge(np.zeros(Ly.ND), p, sealed_once=False).cause == "no_seal"
    d = _released(p, (0.0, 0.0), (0.0, 0.0, 0.0))
    assert judge(d, p, True).success
    d[Ly.D_COLLISION] = 1.0
    assert judge(d, p, True).cause == "tray_collision"
    # sideways 1 m/s: t = sqrt(2·0.08/9.81) = 0.128 s -> 128 mm off: misses the 50 mm box
    d = _released(p, (0.0, 0.0), (0.0, 1.0, 0.0))
    out = judge(d, p, True)
    assert out.cause == "missed_box" and out.landing_offset_m is not None
    assert out.landing_offset_m[0] == pytest.approx(math.sqrt(2 * 0.08 / 9.81), rel=1e-9)
    d = np.zeros(Ly.ND)
    assert judge(d, p, True).cause == "not_released"
