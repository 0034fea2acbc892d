r"""The load the arm is measured to hold before the release (phase (E), docs/feedback.md
"The measured load at the release").

The release feedforward (:mod:`softarm.control.release_ff`) removes the load's gravity
compensation :math:`\Delta p_{ff}(m)` at the ejection. With a known object the stack removes the
*believed* mass :math:`m_b`, but each object differs (the twin draws ±5 %), and the part of its
weight the feedforward did not compensate is held by the feedback (integrator and the sag). At
the release that part keeps pushing until the 50 Hz loop reacts: on the default run the worst
ejection errors are those of the heaviest objects (the β error two samples after the command
correlates −0.90 with the true mass, −8.9°/kg).

What the arm holds is measured by the stack's own command and the measured angle over the last
``n`` samples before the release window (the place dwell, set point constant): the static
balance of the identified model (:func:`softarm.control.feedforward.static_hold_dp`),

.. math:: \bar u = \frac{k}{\eta}\bar\theta + \Delta p_{ff}(\hat m), \qquad
    \hat m = \frac{\bar u - h(\bar\theta, 0)}{h(\bar\theta, 1) - h(\bar\theta, 0)},

with :math:`\bar u` the mean commanded Δp [bar] and :math:`\bar\theta` the mean measured angle
[rad] on the axis carrying the load's torque, and h the static hold of that axis (it is affine
in the mass). :math:`\hat m` is biased by the model's static error (the identified η, k and the
link's torque; on the default twin ≈ −0.04 kg), but the bias repeats from cycle to cycle, so
the stack learns it: over the joint learning each cycle records
:math:`o_j = \hat m_j - m_{b,j}`, the reference :math:`\bar o` is the mean of the last
``window`` of them, and the load removed at the release is

.. math:: m_b + \Delta m, \qquad \Delta m = \mathrm{clip}(\hat m - m_b - \bar o,\
    -f\,m_b,\ f\,m_b)

(f = ``max_fraction``). Until a reference exists :math:`\Delta m = 0` (the believed load, as
without this module). Nothing here runs at 1 kHz: one mean over a few 50 Hz samples per cycle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from softarm.arm_spec import UPRIGHT
from softarm.control.feedback import LPVModelLike
from softarm.control.feedforward import static_hold_dp
from softarm.model.params import AXES, Axis


def held_load_kg(
    model: LPVModelLike,
    axis: Axis,
    pbar_bar: float,
    samples: Sequence[tuple[float, float, float, float]],
    gravity_dir: Sequence[float] = UPRIGHT,
) -> float:
    """The load [kg] the static balance of the identified model attributes to the mean of
    ``samples`` (each: commanded Δp_α, Δp_β [bar], measured α, β [rad]) on ``axis`` at
    stiffness ``pbar_bar`` [bar] (module docstring); NaN without samples or without a load
    torque on ``axis``."""
    if not samples:
        return math.nan
    n = AXES.index(axis)
    mean = [sum(s[i] for s in samples) / len(samples) for i in range(4)]
    a, b = mean[2], mean[3]
    g = tuple(gravity_dir)
    h0 = static_hold_dp(model, a, b, pbar_bar, 0.0, gravity_dir=g)[n]  # type: ignore[arg-type]
    h1 = static_hold_dp(model, a, b, pbar_bar, 1.0, gravity_dir=g)[n]  # type: ignore[arg-type]
    if abs(h1 - h0) < 1e-12:
        return math.nan
    return (mean[n] - h0) / (h1 - h0)


@dataclass
class LoadReference:
    """The learnt offset of the measured load from the believed one [kg] (module docstring).

    Attributes
    ----------
    window : int
        Number of the latest cycles whose offsets make the reference, ≥ 1.
    max_fraction : float
        Largest correction as a fraction f of the believed load, in (0, 1].
    frozen : bool
        No more offsets recorded (the trials after the learning use the reference fixed).
    reference_kg : float or None
        The reference offset :math:`\\bar o` [kg] when frozen (from ``joint/release_timing.json``).
    offsets_kg : list of float
        The recorded offsets :math:`o_j` [kg], one per learning cycle.
    """

    window: int = 10
    max_fraction: float = 0.25
    frozen: bool = False
    reference_kg: float | None = None
    offsets_kg: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window!r}")
        if not 0.0 < self.max_fraction <= 1.0:
            raise ValueError(f"max_fraction must be in (0, 1], got {self.max_fraction!r}")

    def reference(self) -> float | None:
        """:math:`\\bar o` [kg]: the fixed one when frozen, else the mean of the last ``window``
        offsets (None before the first)."""
        if self.frozen or not self.offsets_kg:
            return self.reference_kg
        last = self.offsets_kg[-self.window :]
        return sum(last) / len(last)

    def correction(self, measured_kg: float, believed_kg: float) -> float:
        """Δm [kg] for this cycle's measured load and the believed one (0 without a reference,
        a non-finite measurement or no believed load)."""
        ref = self.reference()
        if ref is None or not math.isfinite(measured_kg) or believed_kg <= 0.0:
            return 0.0
        lim = self.max_fraction * believed_kg
        return min(max(measured_kg - believed_kg - ref, -lim), lim)

    def record(self, measured_kg: float, believed_kg: float) -> None:
        """Record this cycle's offset :math:`\\hat m - m_b` (ignored when frozen, non-finite or
        without a believed load)."""
        if self.frozen or not math.isfinite(measured_kg) or believed_kg <= 0.0:
            return
        self.offsets_kg.append(measured_kg - believed_kg)
