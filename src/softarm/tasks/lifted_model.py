"""The lifted-model correction of a learning problem (``learning.lifted_model_update``).

Builds :class:`softarm.ilc.broyden.LiftedModelUpdate` from what the learning was certified with:
the nominal lifted map per axis (:func:`softarm.tasks.learning.nominal_systems`, lifted over the
task's N samples) and the certified plant set (:func:`softarm.tasks.learning.certificate_plants`),
on which every corrected law must stay monotone. Only the identified model and the settings are
used.
"""

from __future__ import annotations

import math
from typing import Any

from softarm.ilc.broyden import BroydenSettings, LiftedModelUpdate
from softarm.ilc.lifted import lifted_matrix
from softarm.model.params import AXES


def lifted_model_update(model: Any, fb: Any, n: int, settings: Any) -> LiftedModelUpdate | None:
    """The correction of ``settings.lifted_model_update`` over ``n`` samples (None: off)."""
    from softarm.tasks import learning as lt

    if settings.lifted_model_update == "none":
        return None
    if settings.constraints and settings.qp_solver != "workset":
        raise ValueError(
            "learning.lifted_model_update=broyden with learning.constraints needs "
            f"learning.qp_solver=workset, got {settings.qp_solver!r}"
        )
    nominal = lt.nominal_systems(model, fb)
    plants: dict[str, dict[str, Any]] = {
        a: {
            k: lifted_matrix(s, n) for k, s in lt.certificate_plants(model, fb, a, settings).items()
        }
        for a in AXES
    }
    bs = BroydenSettings(
        noise_rad=math.radians(settings.lifted_model_noise_deg),
        damping=settings.lifted_model_damping,
        snr=settings.lifted_model_snr,
        row_floor=settings.lifted_model_row_floor,
    )
    return LiftedModelUpdate({a: lifted_matrix(nominal[a], n) for a in AXES}, bs, plants)
