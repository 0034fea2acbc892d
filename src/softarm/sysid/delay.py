r"""Transport delay τ of the arm, estimated from the phase beside the rational model.

The measured frequency points (motion-capture latency and input hold already removed by the
estimator) follow

.. math:: \hat G(i\omega) = \frac{\eta}{(T i\omega + 1)(J (i\omega)^2 + d\, i\omega + k)}\,
    e^{-i\omega\tau}

with one τ [s] for both axes and every p̄ (the pneumatic lines and the valve board's dead time do
not depend on the stiffness). τ is found by *profiling*: for a candidate τ the points are
multiplied by :math:`e^{i\omega\tau}` and the rational model is fitted per axis and level
(:func:`softarm.sysid.fit.fit_axis`, relative-error weights with a floor of ``REL_FLOOR``); the
profile :math:`\chi^2(\tau)` is the sum of the weighted residuals.

The search. The phase of a delay wraps, so the profile of the full band has a local minimum
about every :math:`1/f_{max}`; a search must sample it finer than that and must judge every
candidate on *all* frequencies:

1. a grid of step :math:`h = 1/(8 f_{max})` over :math:`[0, \tau_{max}]` of the cheap linear
   (Levy / Sanathanan–Koerner) cost of the middle level of each axis over the whole band
   (:func:`softarm.sysid.fit.linear_fit_cost`, ``inf`` where no physical candidate exists);
2. the ``N_CANDIDATES`` lowest local minima of that grid are candidates. A run of grid points
   with no physical linear candidate next to a candidate is not evidence against it (the linear
   estimate of a structure with viscoelastic creep or a link mode is often unphysical near the
   true τ): the candidate's window extends over that run (at most ``MAX_WINDOW_STEPS`` steps
   each side) and is scanned with the output-error fits (:func:`softarm.sysid.fit.fit_axis`) of
   the same levels; without any physical grid point the whole range is scanned that way;
3. the best of those output-error costs is refined by a bounded scalar minimisation of the
   profile of every level over ±h.

A coarse-to-fine search that first fits only the points below 1 Hz is *not* used: there the
delay's phase (13° at 1 Hz for 37 ms) is below the misfit of the structure to the twin's
creep (the gain *falls* by 2 % from 0.3 to 0.8 Hz), no physical linear fit exists near the true
τ, and the only physical ones lie at aliases near τ_max (2.43 s for a 37 ms delay); a search
confined to ±2 coarse steps around such a point cannot come back. τ and T are not confused: a
lag T also attenuates (|G| falls as :math:`1/\sqrt{1 + \omega^2 T^2}`), a delay does not.

Uncertainty: :math:`\sigma_\tau^2 = 2 s^2 / (\partial^2 \chi^2 / \partial \tau^2)` from the
curvature of the profile at the optimum (central difference), with
:math:`s^2 = \max(1, \chi^2/\nu)` absorbing the model error. A τ below ``2 σ_τ`` or below
``MIN_DELAY_S`` is not supported by the data and is reported as 0 (the ``estimate_s`` keeps the
raw value).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize_scalar

from softarm.model.params import Axis, AxisParams
from softarm.sysid.estimator import FrequencyPoint
from softarm.sysid.fit import fit_axis, linear_fit_cost

#: Distinct frequencies below which τ is not estimated (a common phase slope needs them).
MIN_FREQUENCIES = 4

Points = Mapping[Axis, Mapping[float, Sequence[FrequencyPoint]]]
REL_FLOOR = 0.02  # relative error floor of the profile's weights (model error of the structure)
MIN_DELAY_S = 1e-3  # below one inner tick a delay is indistinguishable from the lag T
N_CANDIDATES = 3  # local minima of the linear grid judged by the output-error fits
MAX_WINDOW_STEPS = 8  # grid steps a window extends over points without a physical linear fit


@dataclass(frozen=True)
class DelayEstimate:
    """Result of :func:`estimate_transport_delay`.

    Attributes
    ----------
    delay_s : float
        τ [s] used by the model (0 when not supported by the data, see module docstring).
    std_s : float
        σ_τ [s] from the profile curvature (0 when τ is stated or reported as 0: the model then
        has no delay, the lag T carries the raw estimate).
    estimate_s : float
        Raw minimiser of the profile [s].
    source : str
        ``"estimated"`` or ``"stated"``.
    chi2_ratio : float
        χ²(0) / χ²(τ̂): how much the delay improves the fit (1 when stated).
    """

    delay_s: float
    std_s: float
    estimate_s: float
    source: str
    chi2_ratio: float = 1.0

    def as_dict(self) -> dict[str, float | str]:
        """JSON-ready summary."""
        return {
            "delay_s": self.delay_s,
            "std_s": self.std_s,
            "estimate_s": self.estimate_s,
            "source": self.source,
            "chi2_ratio": self.chi2_ratio,
        }


def compensate(points: Points, delay_s: float) -> dict[Axis, dict[float, list[FrequencyPoint]]]:
    r"""The points with the delay removed, :math:`\hat G\,e^{i 2\pi f \tau}` (same variances)."""
    out: dict[Axis, dict[float, list[FrequencyPoint]]] = {}
    for ax, levels in points.items():
        out[ax] = {}
        for pb, pts in levels.items():
            out[ax][pb] = [
                replace(p, G=complex(p.G * np.exp(2j * np.pi * p.freq_hz * delay_s))) for p in pts
            ]
    return out


class _Profile:
    """χ²(τ) over a set of (axis, level) point lists, warm-starting each fit."""

    def __init__(
        self, groups: Sequence[Sequence[FrequencyPoint]], jj: float, warm: bool = False,
        linear: bool = False,
    ) -> None:  # fmt: skip
        self.groups = [sorted(g, key=lambda p: p.freq_hz) for g in groups if len(g) >= 3]
        self.jj = jj
        self.warm = warm
        self.linear = linear
        self.starts: dict[int, AxisParams] = {}
        self.dof = sum(2 * len(g) - 4 for g in self.groups)

    def __call__(self, tau: float, f_max_hz: float = math.inf) -> float:
        total = 0.0
        for i, g in enumerate(self.groups):
            pts = [p for p in g if p.freq_hz <= f_max_hz]
            if len(pts) < 3:
                continue
            comp = [replace(p, G=complex(p.G * np.exp(2j * np.pi * p.freq_hz * tau))) for p in pts]
            if self.linear:
                total += linear_fit_cost(comp, self.jj, var_floor_rel=REL_FLOOR)
                continue
            try:
                start = self.starts.get(i) if self.warm else None
                fit = fit_axis(comp, self.jj, var_floor_rel=REL_FLOOR, start=start)
            except (ValueError, np.linalg.LinAlgError):
                return math.inf
            if self.warm and i not in self.starts:
                self.starts[i] = fit.params
            total += fit.chi2
        return total


def _candidate_windows(costs: np.ndarray) -> list[tuple[int, int]]:
    """Index windows [i0, i1] of the grid around its best local minima (module docstring, 2).

    A local minimum is a finite cost not above its finite neighbours; its window extends over
    adjacent runs of ``inf`` (no physical linear fit) by at most ``MAX_WINDOW_STEPS``. Without a
    finite cost the window is the whole grid.
    """
    n = costs.size
    fin = np.isfinite(costs)
    if not np.any(fin):
        return [(0, n - 1)]
    minima: list[int] = []
    for j in np.flatnonzero(fin).tolist():
        left = costs[j - 1] if j > 0 else math.inf
        right = costs[j + 1] if j + 1 < n else math.inf
        if costs[j] <= left and costs[j] <= right:
            minima.append(int(j))
    minima.sort(key=lambda j: float(costs[j]))
    out: list[tuple[int, int]] = []
    for i in minima[:N_CANDIDATES]:
        i0 = i - 1
        while i0 > 0 and not fin[i0] and i - i0 < MAX_WINDOW_STEPS:
            i0 -= 1
        i1 = i + 1
        while i1 < n - 1 and not fin[i1] and i1 - i < MAX_WINDOW_STEPS:
            i1 += 1
        out.append((max(i0, 0), min(i1, n - 1)))
    return out


def estimate_transport_delay(
    points: Points, inertia_kg_m2: float, *, max_delay_s: float | None = None
) -> DelayEstimate:
    """Estimate τ [s] from the frequency points of both axes (see module docstring).

    Parameters
    ----------
    points : mapping
        ``points[axis][pbar_bar]`` → frequency points (ZOH- and latency-corrected) [rad/bar].
    inertia_kg_m2 : float
        J at m = 0 [kg·m²] (fixed in the fits).
    max_delay_s : float, optional
        Largest τ searched [s]; default 0.75 / f_min (the delay's phase at the lowest frequency
        stays below 270°), at most 5 s.
    """
    groups = [list(pts) for levels in points.values() for pts in levels.values()]
    freqs = sorted({p.freq_hz for g in groups for p in g})
    if len(freqs) < MIN_FREQUENCIES:
        raise ValueError(
            f"need at least {MIN_FREQUENCIES} frequencies to estimate a transport delay; state "
            "experiments.identification.transport_delay_s to fit without estimating it"
        )
    f_min, f_top = freqs[0], freqs[-1]
    tau_max = min(5.0, 0.75 / f_min) if max_delay_s is None else float(max_delay_s)
    # the grid uses the middle level of each axis (τ is common to all)
    mids = []
    for levels in points.values():
        keys = sorted(levels)
        if keys:
            mids.append(list(levels[keys[len(keys) // 2]]))
    step = 1.0 / (8.0 * f_top)
    grid = np.arange(0.0, tau_max + 0.5 * step, step)
    grid = grid[grid <= tau_max + 1e-12]
    linear = _Profile(mids, inertia_kg_m2, linear=True)
    costs = np.array([linear(float(t)) for t in grid])
    output_error = _Profile(mids, inertia_kg_m2)
    judged: dict[int, float] = {}
    for i0, i1 in _candidate_windows(costs):
        for i in range(i0, i1 + 1):
            if i not in judged:
                judged[i] = output_error(float(grid[i]))
    tau = float(grid[min(judged, key=lambda i: (judged[i], i))])
    full = _Profile(groups, inertia_kg_m2, warm=True)
    full(tau)  # the warm starts: fits at the grid's optimum
    res = minimize_scalar(
        full, bounds=(max(0.0, tau - step), min(tau_max, tau + step)), method="bounded",
        options={"xatol": 2e-4},
    )  # fmt: skip
    tau_hat = float(res.x)
    c_hat = float(res.fun)
    h = max(1e-4, 0.02 * step)
    t0 = max(tau_hat, h)
    curv = (full(t0 + h) - 2.0 * full(t0) + full(t0 - h)) / (h * h)
    s2 = max(1.0, c_hat / max(full.dof - 1, 1))
    std = math.sqrt(2.0 * s2 / curv) if curv > 0 else math.inf
    keep = tau_hat >= MIN_DELAY_S and tau_hat >= 2.0 * std
    return DelayEstimate(
        delay_s=tau_hat if keep else 0.0,
        std_s=(std if math.isfinite(std) else tau_max) if keep else 0.0,
        estimate_s=tau_hat,
        source="estimated",
        chi2_ratio=full(0.0) / c_hat if c_hat > 0 else math.inf,
    )


def resolve_transport_delay(
    points: Points, inertia_kg_m2: float, stated_s: float | None, hold_rate_hz: float | None = None
) -> DelayEstimate:
    """The stated τ (σ = 0) or, with ``stated_s`` None, :func:`estimate_transport_delay`.

    An estimate below half a hold period ``0.5 / hold_rate_hz`` [s] is reported as 0: it rounds
    to no sample of the discrete loop, and in the controller's band the lag T describes it
    (the default twin's ≈ 7 ms of valve and pressure-loop dead time at 50 Hz).
    """
    if stated_s is not None:
        if not (math.isfinite(stated_s) and stated_s >= 0):
            raise ValueError(f"transport_delay_s must be finite and >= 0, got {stated_s!r}")
        return DelayEstimate(float(stated_s), 0.0, float(stated_s), "stated")
    est = estimate_transport_delay(points, inertia_kg_m2)
    if hold_rate_hz is not None and est.delay_s < 0.5 / hold_rate_hz:
        return replace(est, delay_s=0.0, std_s=0.0)
    return est
