r"""The release feedforward of one cycle (:mod:`softarm.control.release_ff`) and its timing
update (:mod:`softarm.control.release_timing`), as the grip-scheduled policy uses them.

At the first sample of the design window (``n_before`` samples before the ejection command
:math:`k_E`) the weights are designed from the identified model at the set point and p̄ of
:math:`k_E`, the believed load and the current delay estimate. At :math:`k_E + 1` the measured
:math:`\Delta^2 e` of the design's axis updates the estimate for the next cycle.

With the timing's :class:`~softarm.control.release_load.LoadReference` (a known object), the
load removed is the believed one plus the measured deviation Δm: the load the arm held over the
``n_hold`` samples before the window (commanded Δp and measured angle,
:func:`~softarm.control.release_load.held_load_kg`) less the believed load and the learnt
offset; each learning cycle records its offset at :math:`k_E + 1`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

from softarm.backends.base import Measurement, Vacuum
from softarm.control.release_bound import release_torque_nm
from softarm.control.release_ff import ReleaseDesign, release_sensitivity, release_weights
from softarm.control.release_load import LoadReference, held_load_kg
from softarm.control.release_timing import ReleaseTiming
from softarm.control.trajectories import Trajectory
from softarm.model.params import AXES, Axis


class ReleaseSchedule:
    """Release weights of one cycle and the measured timing feedback (module docstring)."""

    def __init__(
        self,
        model: Any,
        traj: Trajectory,
        vacuum: Sequence[Vacuum],
        timing: ReleaseTiming,
        gravity_dir: Sequence[float],
        n_before: int = 1,
        n_after: int = 2,
        n_hold: int = 5,
    ) -> None:
        ejects = [k for k, v in enumerate(vacuum) if v == Vacuum.EJECT]
        self.eject_at: int | None = ejects[0] if ejects else None
        self.model, self.traj, self.timing, self.g_dir = model, traj, timing, gravity_dir
        self.n_before, self.n_after = n_before, n_after
        self.design: ReleaseDesign | None = None
        self.axis: Axis = "beta"
        self.mass_kg = 0.0
        self.torque_nm = 0.0
        self._errors: dict[int, tuple[float, float]] = {}
        self._hold: deque[tuple[float, float, float, float]] = deque(maxlen=n_hold)
        self.measured_kg = math.nan
        self.load_dev_kg = 0.0  # Δm: the measured load's deviation removed with the believed

    def weight(self, n: int, mass_kg: float) -> float | None:
        """:math:`w_{n - k_E}` at sample n (None before the window or without an ejection);
        designed at the window's first sample for the believed load ``mass_kg`` [kg]."""
        k_e = self.eject_at
        if k_e is None or n < k_e - self.n_before:
            return None
        if self.design is None:
            t = self.traj
            a, b, pbar = float(t.alpha_rad[k_e]), float(t.beta_rad[k_e]), float(t.pbar_bar[k_e])
            m = max(mass_kg, 0.0)
            tau = release_torque_nm(self.model, a, b, pbar, m, self.g_dir)
            self.axis = max(AXES, key=lambda ax: abs(tau[ax]))
            self.mass_kg, self.torque_nm = m, tau[self.axis]
            self.design = release_weights(
                self.model, self.axis, pbar, m, t.dt_s, self.timing.delay_s, self.torque_nm,
                n_before=self.n_before, n_after=self.n_after,
            )  # fmt: skip
            load = self.timing.load
            if load is not None and m > 0.0 and len(self._hold) == self._hold.maxlen:
                hold = list(self._hold)
                self.measured_kg = held_load_kg(self.model, self.axis, pbar, hold, self.g_dir)
                self.load_dev_kg = load.correction(self.measured_kg, m)
        return self.design.weight(n - k_e)

    def hold_sample(self, step: int, meas: Measurement, dp_bar: tuple[float, float]) -> None:
        """Record the command ``dp_bar`` (Δp_α, Δp_β) [bar] of ``step`` and its measured angles
        before the release window (valid frames only; the last ``n_hold`` are kept)."""
        k_e = self.eject_at
        if k_e is None or step >= k_e - self.n_before or not bool(meas.valid):
            return
        y = (float(meas.alpha_rad), float(meas.beta_rad))
        if all(math.isfinite(v) for v in (*y, *dp_bar)):
            self._hold.append((float(dp_bar[0]), float(dp_bar[1]), y[0], y[1]))

    def observe(self, step: int, meas: Measurement, sp_rad: tuple[float, float]) -> None:
        """Record e = SP − y of the design's axis at k_E − 1, k_E, k_E + 1 (valid frames only);
        at k_E + 1 update the timing estimate (:meth:`ReleaseTiming.update`)."""
        k_e = self.eject_at
        if k_e is None or self.design is None or not k_e - 1 <= step <= k_e + 1:
            return
        n = AXES.index(self.axis)
        y = float(meas.alpha_rad if n == 0 else meas.beta_rad)
        if not (bool(meas.valid) and math.isfinite(y)):
            return
        self._errors[step - k_e] = (sp_rad[n] - y, float(meas.time_s - meas.capture_time_s))
        if step == k_e + 1 and len(self._errors) == 3 and self.mass_kg > 0.0:
            e = [self._errors[j][0] for j in (-1, 0, 1)]
            ages = (self._errors[-1][1], self._errors[0][1], self._errors[1][1])
            pred, sens = release_sensitivity(
                self.model, self.axis, float(self.traj.pbar_bar[k_e]), self.design,
                self.mass_kg, self.traj.dt_s, ages, self.torque_nm,
            )  # fmt: skip
            self.timing.update(e[2] - 2.0 * e[1] + e[0], sens, pred)
        if step == k_e + 1 and self.timing.load is not None:
            self.timing.load.record(self.measured_kg, self.mass_kg)


def load_reference(cfg: Any, reference_kg: float | None = None) -> LoadReference | None:
    """The learnt load offset for ``cfg`` (``pick_and_place.release_load: measured`` with a
    known object; None otherwise); frozen at ``reference_kg`` [kg] if given (the trials)."""
    pp = cfg.pick_and_place
    if pp.release_load != "measured" or pp.object_mass_prior_kg is not None:
        return None
    if reference_kg is None:
        return LoadReference()
    return LoadReference(frozen=True, reference_kg=float(reference_kg))
