"""Fixtures for the ILC tests (the cases themselves live in ``ilc_cases``)."""

from __future__ import annotations

import numpy as np
import pytest
from ilc_cases import DT, N, smooth_reference

from softarm.ilc import DiscreteSISO, closed_loop_example, lifted_matrix


@pytest.fixture
def plant() -> DiscreteSISO:
    return closed_loop_example(20.0, 0.02, DT, label="nominal")


@pytest.fixture
def P(plant: DiscreteSISO) -> np.ndarray:
    return lifted_matrix(plant, N)


@pytest.fixture
def reference() -> np.ndarray:
    return smooth_reference()
