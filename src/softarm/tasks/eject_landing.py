r"""The landing error the ejection's ballistic model misses, measured by the stack per object mass.

:func:`softarm.tasks.eject_schedule.eject_offset` predicts the landing of a release from the
planned pose with the tip at rest. With an object of unknown mass the learnt correction is the
mass-averaged one, and a heavy object reaches the place pose late: at the start of the ejection
it is still swinging through it (on the default twin α̇ ≈ 0.8 rad/s at 0.36 kg, ≈ 0 near
0.2 kg), so it lands up to 30 mm from where the model says, and the nominal pose it keeps for a
heavy object (its Δv = I/m is small) misses the box.

The stack measures that error on every cycle, from its own measurements only: at the first
sample of (E) the policy forms the landing of a release from the *measured* tip state —
angles θ_E and rates from the second-order backward difference
:math:`\dot\theta_E = (3\theta_E - 4\theta_{E-1} + \theta_{E-2})/(2\,dt)` of the 50 Hz
frames — and subtracts the model's landing at the planned pose, both for the believed mass
m̂ and the nominal impulse (:func:`landing_residual`). The residual r(m̂) = (r_y, r_z) [m] of
the joint learning's last half (the iterations whose corrections the trials average) is kept
in ``RUN/joint/eject_landing.json`` (:func:`write_landing_residual`) and smoothed over m̂ by a
local-linear Gaussian-kernel regression (:class:`LandingResidual`): bandwidth
h = (m_hi − m_lo)/8 of the prior range, the query clamped to the measured masses (no
extrapolation). The trials' ejection schedule adds r(m̂) to every predicted landing, so a heavy
object's release pose moves against its measured swing as a light object's moves against its
larger Δv. Only with the mass unknown (the known-mass default is unchanged). Each sample keeps
the release rate its plan had (:mod:`softarm.tasks.eject_swing`): the trials swing through the
release only where at least half of the kernel weight at m̂ was measured on swings, i.e. where
the learnt correction has learnt to track one (:meth:`LandingResidual.swing_share`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softarm.tasks.eject_schedule import EjectModel, measured_landing_offset
from softarm.tasks.eject_swing import ReleasePlan

FILE = "eject_landing.json"
MIN_SAMPLES = 3


def landing_residual(
    em: EjectModel,
    mass_kg: float,
    plan: tuple[float, float] | ReleasePlan,
    frames: Iterable[tuple[float, float]],
    dt_s: float,
    frame_s: float = 0.0,
) -> tuple[float, float] | None:
    r"""(r_y, r_z) [m]: the landing predicted from the measured tip state at the release minus
    the one predicted from the frames a tip tracking the plan exactly would give (the plan's
    angles at the same frame times, the same difference formula), both for ``mass_kg`` and the
    nominal impulse. ``plan``: the release plan (:class:`~softarm.tasks.eject_swing.ReleasePlan`)
    or the static offset (δα, δβ) [rad] from the place pose; ``frame_s``: the time of frame E
    relative to the ejection command [s] (minus its age; a static plan does not depend on it).
    ``frames``: the measured (α, β) [rad] of samples E−2, E−1, E; None if any is not finite."""
    th = np.asarray(list(frames), dtype=float)
    if th.shape != (3, 2) or not np.all(np.isfinite(th)) or mass_kg <= 0:
        return None
    if not isinstance(plan, ReleasePlan):
        plan = ReleasePlan(plan[0], plan[1])
    a0, b0 = math.radians(em.place_alpha_deg), math.radians(em.place_beta_deg)
    # the frames a tip tracking the plan exactly would give (the same difference formula)
    planned = [(a0 + plan.dalpha_rad, b0 + plan.beta(frame_s - k * dt_s)[0]) for k in (2, 1, 0)]
    meas, pred = (_frames_landing(em, mass_kg, f, dt_s) for f in (th, np.asarray(planned)))
    return meas[0] - pred[0], meas[1] - pred[1]


def _frames_landing(
    em: EjectModel, mass_kg: float, th: np.ndarray, dt_s: float
) -> tuple[float, float]:
    """Landing offset [m] of a release at frame 2 of ``th`` (3 × (α, β) [rad]) moving at its
    second-order backward difference, nominal impulse."""
    rate = (3.0 * th[2] - 4.0 * th[1] + th[0]) / (2.0 * dt_s)
    return measured_landing_offset(
        em, mass_kg, (th[2, 0], th[2, 1]), (rate[0], rate[1]), em.impulse_ns
    )


@dataclass(frozen=True)
class LandingResidual:
    r"""r(m) from samples (m_k, r_k): local-linear regression with Gaussian weights
    :math:`w_k = \exp(-\tfrac12 ((m_k - m)/h)^2)`, the slope ridge-regularised by
    :math:`(h/4)^2 \sum w_k` (a cluster of samples at one mass gives their weighted mean), the
    query clamped to [min m_k, max m_k]."""

    masses_kg: tuple[float, ...]
    residual_y_m: tuple[float, ...]
    residual_z_m: tuple[float, ...]
    bandwidth_kg: float
    release_rates_rad_s: tuple[float, ...] = ()

    def swing_share(self, mass_kg: float) -> float:
        r"""The kernel-weighted share of the samples near ``mass_kg`` measured on a release
        with a swing (planned β̇ ≠ 0), :math:`\sum_k w_k [\dot\beta_k \ne 0] / \sum_k w_k`
        with the weights of :meth:`__call__` at the unclamped query (0 without rates)."""
        if len(self.release_rates_rad_s) != len(self.masses_kg) or not self.masses_kg:
            return 0.0
        m = np.asarray(self.masses_kg, dtype=float)
        w = np.exp(-0.5 * ((m - mass_kg) / self.bandwidth_kg) ** 2)
        swung = np.asarray(self.release_rates_rad_s, dtype=float) != 0.0
        total = float(np.sum(w))
        return float(np.sum(w[swung])) / total if total > 0 else 0.0

    def __call__(self, mass_kg: float) -> tuple[float, float]:
        """(r_y, r_z) [m] at ``mass_kg``."""
        m = np.asarray(self.masses_kg, dtype=float)
        q = min(max(mass_kg, float(m.min())), float(m.max()))
        h = self.bandwidth_kg
        w = np.exp(-0.5 * ((m - q) / h) ** 2)
        mean_m = float(np.sum(w * m) / np.sum(w))
        dm = m - mean_m
        denom = float(np.sum(w * dm**2)) + (h / 4.0) ** 2 * float(np.sum(w))
        out = []
        for r in (np.asarray(self.residual_y_m), np.asarray(self.residual_z_m)):
            mean_r = float(np.sum(w * r) / np.sum(w))
            slope = float(np.sum(w * dm * (r - mean_r))) / denom
            out.append(mean_r + slope * (q - mean_m))
        return out[0], out[1]


def fit_landing_residual(
    samples: Iterable[tuple[float, ...]], prior_kg: tuple[float, float]
) -> LandingResidual | None:
    """:class:`LandingResidual` of the samples (m̂ [kg], r_y [m], r_z [m][, planned release
    rate β̇ [rad/s], 0 if absent]) with the bandwidth (hi − lo)/8 of the prior range; None with
    fewer than :data:`MIN_SAMPLES` finite ones."""
    rows = [s for s in samples if _usable(s)]
    if len(rows) < MIN_SAMPLES:
        return None
    h = max((prior_kg[1] - prior_kg[0]) / 8.0, 1e-3)
    m, ry, rz = (tuple(float(r[i]) for r in rows) for i in range(3))
    rates = tuple(float(r[3]) if len(r) > 3 else 0.0 for r in rows)
    return LandingResidual(m, ry, rz, h, rates)


class UpdatedLandingResidual:
    r"""The learnt residual r(m̂) refined by the trials' own measurements.

    The joint learning's samples were each measured with another iterate's correction, the
    trials run the kept one: on the campaign's range run the learning's samples scatter
    −74…+27 mm about the trials' own residuals, which lie on a smooth curve in m̂ within a few mm
    (+5…+11 mm at 0.05–0.16 kg, −13…−20 mm at 0.28–0.35 kg); the learning's fit said +18 mm at
    0.125 kg, the trials then measured +6…+9 mm, and 0.12 kg objects landed 30–34 mm out.
    After each trial that the stack did not measure as failed (no ``measured.deviation``), its
    (m̂, r) at the release (:func:`record_sample`) joins the trials' samples, and at a mass m

    .. math::

        r(m) = \frac{W_T(m)\, r_T(m) + r_L(m)}{W_T(m) + 1},\qquad
        W_T(m) = \sum_{k \in T} e^{-\frac12 ((m_k - m)/h)^2},

    r_T the trials' own fit and r_L the learning's (:class:`LandingResidual`, same bandwidth
    h): one trial at m weighs as much as the whole learning's fit there (whose local error,
    20–30 mm scatter over a few samples, is several times a trial's), and where no trial was
    near, the learning's fit stands. Only the stack's measurements are read, never the twin's
    judgement. Rebuilt from the trials' manifest on resume (``records``), so a resumed run
    plans as an uninterrupted one.
    """

    def __init__(self, base: LandingResidual, records: Iterable[Mapping[str, Any]] = ()) -> None:
        self.base = base
        self.trials: LandingResidual | None = None
        for rec in records:
            self.add(rec)

    @property
    def added(self) -> int:
        """Trials' samples so far."""
        return 0 if self.trials is None else len(self.trials.masses_kg)

    def add(self, rec: Mapping[str, Any]) -> None:
        """Add one trial record's sample (ignored if measured as failed or without one)."""
        s = trusted_sample(rec)
        if s is None or not _usable(s):
            return
        t = self.trials or LandingResidual((), (), (), self.base.bandwidth_kg, ())
        self.trials = LandingResidual(
            (*t.masses_kg, s[0]),
            (*t.residual_y_m, s[1]),
            (*t.residual_z_m, s[2]),
            t.bandwidth_kg,
            (*t.release_rates_rad_s, s[3]),
        )

    def trial_weight(self, mass_kg: float) -> float:
        """W_T(m): the kernel weight of the trials' samples at ``mass_kg``."""
        if self.trials is None:
            return 0.0
        m = np.asarray(self.trials.masses_kg, dtype=float)
        return float(np.sum(np.exp(-0.5 * ((m - mass_kg) / self.base.bandwidth_kg) ** 2)))

    def __call__(self, mass_kg: float) -> tuple[float, float]:
        """(r_y, r_z) [m] at ``mass_kg``: the blend of the class docstring."""
        ry, rz = self.base(mass_kg)
        w = self.trial_weight(mass_kg)
        if self.trials is None or w == 0.0:
            return ry, rz
        ty, tz = self.trials(mass_kg)
        return (w * ty + ry) / (w + 1.0), (w * tz + rz) / (w + 1.0)

    def swing_share(self, mass_kg: float) -> float:
        """:meth:`LandingResidual.swing_share` of the learning's samples."""
        return self.base.swing_share(mass_kg)


def record_sample(rec: Mapping[str, Any]) -> tuple[float, float, float, float] | None:
    """(m̂, r_y, r_z, planned release rate [rad/s]) of a trial record (its ``mass`` block),
    None if it has no residual."""
    mass = rec.get("mass") or {}
    r = mass.get("eject_residual_m")
    m = mass.get("estimate_at_eject_kg")
    if r is None or m is None:
        return None
    rate = math.radians(float(mass.get("eject_release_rate_deg_s") or 0.0))
    return float(m), float(r[0]), float(r[1]), rate


def trusted_sample(rec: Mapping[str, Any]) -> tuple[float, float, float, float] | None:
    """:func:`record_sample` of a record the stack did not measure as failed (no
    ``measured.deviation``: a missed pick, a lost load), else None."""
    if (rec.get("measured") or {}).get("deviation") is not None:
        return None
    return record_sample(rec)


def _usable(sample: Sequence[float]) -> bool:
    """A sample the fit takes: finite, at a positive m̂."""
    return all(math.isfinite(v) for v in sample) and sample[0] > 0


def write_landing_residual(
    joint_dir: Path, records: Sequence[Mapping[str, Any]], prior_kg: tuple[float, float]
) -> LandingResidual | None:
    """Fit the residual of the last half of the joint learning's ``records`` (those the stack
    did not measure as failed: no ``measured.deviation``) and write ``joint_dir/`` :data:`FILE`
    (nothing written when there are too few samples)."""
    from softarm.results import write_json

    records = [r for r in records if "mass" in r]
    n = len(records)
    half = [r for r in records[n // 2 :] if trusted_sample(r) is not None]
    fit = fit_landing_residual([s for r in half if (s := trusted_sample(r))], prior_kg)
    if fit is not None:
        write_json(
            joint_dir / FILE,
            {
                "rule": "local-linear kernel regression over the last half of the joint learning",
                "iterations": [r.get("iteration") for r in half],
                "masses_kg": list(fit.masses_kg),
                "residual_y_m": list(fit.residual_y_m),
                "residual_z_m": list(fit.residual_z_m),
                "bandwidth_kg": fit.bandwidth_kg,
                "release_rate_rad_s": list(fit.release_rates_rad_s),
            },
        )
    return fit


def load_landing_residual(joint_dir: Path) -> LandingResidual | None:
    """The residual stored in ``joint_dir`` (None if there is none)."""
    import json

    p = joint_dir / FILE
    if not p.is_file():
        return None
    d = json.loads(p.read_text())
    return LandingResidual(
        tuple(d["masses_kg"]),
        tuple(d["residual_y_m"]),
        tuple(d["residual_z_m"]),
        float(d["bandwidth_kg"]),
        tuple(d.get("release_rate_rad_s", ())),  # a file from before the swing: static releases
    )
