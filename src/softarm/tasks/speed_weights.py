r"""Error weights raised where the reference moves fastest (``learning.w_e_speed_emphasis``).

The norm-optimal update minimises a sum of squares; under the valves' rate limits its optimum
puts the error the limits force on the few fastest samples (the 60° return: 2.3° at its two
fastest samples with a uniform :math:`W_e`, docs/constrained_ilc.md), while the acceptance asks
for the largest error. Raising :math:`W_e` there moves the optimum towards the min-max one:

.. math::

    w_{e,k} = w_e \left(1 + (F - 1) \left(\frac{v_k}{\max_i v_i}\right)^{q}\right), \qquad
    v_k = \sqrt{\dot\alpha_{SP,k}^2 + \dot\beta_{SP,k}^2},

with :math:`F` = ``w_e_speed_emphasis`` (1: off, the scalar :math:`w_e`), :math:`q` =
``w_e_speed_power`` and :math:`\dot{(\,)}_{SP}` the central difference of the lifted set point
(SP_1..SP_N) [rad/s]. Both axes get the same diagonal. The weights are fixed before learning
(from the task's reference only), so the certificate covers them as any other weights.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt


def speed_weights(
    references: Sequence[npt.ArrayLike], dt_s: float, settings: Any
) -> npt.NDArray[np.float64] | None:
    """The diagonal :math:`W_e` [1/rad²] of the module docstring from the lifted set points of
    the axes (SP_1..SP_N [rad], sample time ``dt_s`` [s]), or None when off (F = 1)."""
    factor = float(settings.w_e_speed_emphasis)
    if factor == 1.0:
        return None
    speed2 = sum(np.gradient(np.asarray(r, dtype=float), dt_s) ** 2 for r in references)
    v = np.sqrt(np.asarray(speed2, dtype=float))
    rel = v / v.max() if v.max() > 0 else v
    return np.asarray(
        settings.w_e * (1.0 + (factor - 1.0) * rel**settings.w_e_speed_power), dtype=float
    )
