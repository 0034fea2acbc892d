r"""What no causal 50 Hz feedback can reject at the release of the object (phase (E)).

When the cup lets go, the gravity torque the load exerted on the joint vanishes at once. With
the identified model, that torque on axis i at the place pose is
:math:`\tau_i = \eta_i(\bar p)\,(\Delta p_{i,ff}(m) - \Delta p_{i,ff}(0))` [N·m]: exactly the
change of the gravity feedforward (:func:`softarm.control.feedforward.feedforward_pair`)
between the loaded and the unloaded arm. Until the controller reacts, the unloaded joint
(:math:`J_0 \ddot\theta + d\dot\theta + k\theta = \tau_i`, from rest) moves freely:

.. math:: \Delta\theta_i(h) = \tau_i \int_0^h g_i(t)\,dt \approx \frac{\tau_i h^2}{2 J_0}
    \quad (h \ll 1/\omega_n),

with :math:`g_i` the impulse response of :math:`1/(J_0 s^2 + d s + k)`.

A release at a time the stack does not know (the vacuum's purge varies from trial to trial)
falls anywhere inside a sample interval. The command computed at :math:`t_k` used a measurement
taken before it, so the first command that can react is the one at :math:`t_{k+1}`, and the
measurement it reads is already :math:`\Delta\theta(h)` off with h up to one period dt. That
first post-release error is the same for every causal controller running at 1/dt (PID,
higher bandwidth, disturbance observer): :func:`release_error_floor` returns
:math:`\Delta\theta_i(dt)` [°], its worst case over the release phase. Only an action timed
to the release itself (a feedforward synchronised with the ejection, or learning where the
release repeats) can go below it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from softarm.arm_spec import UPRIGHT
from softarm.control.feedback import LPVModelLike, clip_pbar
from softarm.control.feedforward import feedforward_pair
from softarm.model.params import AXES, Axis


def release_torque_nm(
    model: LPVModelLike,
    alpha_rad: float,
    beta_rad: float,
    pbar_bar: float,
    mass_kg: float,
    gravity_dir: Sequence[float] = UPRIGHT,
) -> dict[Axis, float]:
    """Gravity torque [N·m] per axis that the load ``mass_kg`` exerts at the pose (α, β) [rad]
    and that vanishes at its release: η_i (Δp_ff(m) − Δp_ff(0)) from the identified model."""
    if not (math.isfinite(mass_kg) and mass_kg >= 0.0):
        raise ValueError(f"mass_kg must be in [0, inf), got {mass_kg!r}")
    kw = {"alpha_sp_rad": alpha_rad, "gravity_dir": gravity_dir}
    loaded = feedforward_pair(model, beta_rad, pbar_bar, mass_kg, **kw)  # type: ignore[arg-type]
    empty = feedforward_pair(model, beta_rad, pbar_bar, 0.0, **kw)  # type: ignore[arg-type]
    pb = clip_pbar(model, pbar_bar)
    return {a: model.axis_params(a, pb).eta * (loaded[n] - empty[n]) for n, a in enumerate(AXES)}


def free_response_rad(
    model: LPVModelLike, axis: Axis, pbar_bar: float, torque_nm: float, horizon_s: float
) -> float:
    """Angle [rad] the unloaded joint of ``axis`` moves in ``horizon_s`` [s] from rest under a
    torque step ``torque_nm`` [N·m] with the actuation unchanged (exact: matrix exponential of
    the (θ, ω) dynamics with the step as an input)."""
    if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
        raise ValueError(f"horizon_s must be in [0, inf), got {horizon_s!r}")
    p = model.axis_params(axis, clip_pbar(model, pbar_bar))
    J = model.inertia(0.0)
    M = np.zeros((3, 3))
    M[:2, :2] = [[0.0, 1.0], [-p.k / J, -p.d / J]]
    M[1, 2] = 1.0 / J
    return float(scipy.linalg.expm(M * horizon_s)[0, 2] * torque_nm)


def release_error_floor(
    model: LPVModelLike,
    alpha_rad: float,
    beta_rad: float,
    pbar_bar: float,
    mass_kg: float,
    dt_s: float,
    gravity_dir: Sequence[float] = UPRIGHT,
) -> dict[Axis, float]:
    """|Δθ_i(dt)| [°] per axis: the error the first post-release measurement shows whatever the
    causal controller (module docstring), for a release at the worst phase of the sample."""
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be in (0, inf), got {dt_s!r}")
    tau = release_torque_nm(model, alpha_rad, beta_rad, pbar_bar, mass_kg, gravity_dir)
    return {a: abs(math.degrees(free_response_rad(model, a, pbar_bar, tau[a], dt_s))) for a in AXES}
