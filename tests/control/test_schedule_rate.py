"""The scheduled-load analysis: frozen stability over the grid and the slowly-varying bound."""

from __future__ import annotations

import math

import pytest
from _control_standin import StandInModel

from softarm.control.feedback import FeedbackConfig
from softarm.control.schedule_rate import rate_bound

MODEL = StandInModel()
FB = FeedbackConfig(kappa_alpha=1.0, kappa_beta=1.0)


def test_bound_is_finite_when_scheduled_at_or_above_the_load() -> None:
    r = rate_bound(MODEL, FB, (0.05, 0.35), pbar_levels=[1.1])
    assert 0.0 < r < math.inf


def test_a_schedule_far_below_the_load_is_refused() -> None:
    # scheduled 0.1 kg below the load the frozen loop is unstable: no rate makes it stable
    with pytest.raises(ValueError, match="not stable"):
        rate_bound(MODEL, FB, (0.05, 0.35), pbar_levels=[1.1], below_kg=0.3)
