r"""Stability of the mass-scheduled loop for *every* schedule in a set: a Lyapunov function by LMI.

Between grip events the plant's load m is fixed and the controller is scheduled on m̃_n (the
rate-limited estimate, 50 Hz). The realised closed loop of one axis at a frozen p̄ (plant, pressure
lag, sample and hold, controller: :func:`softarm.control.closed_loop.realised_closed_loop`) is
then the time-varying system

.. math:: x_{n+1} = A(\tilde m_n; m)\, x_n .

The scheduled load enters the realised controller only through its output gains (the derivative
gain κJ(m̃) in :math:`C_c, D_c`; the state update of the roll-off and the integrator does not
depend on m̃), so A is *affine* in m̃, and this recursion is exact for a schedule changing at any
rate, not only for a slowly varying one.

Theorem (the certificate)
    Let :math:`\sigma(m)` be the frozen floor: the lowest scheduled load at which every frozen
    loop (both axes, every p̄ level) with plant load m is still Schur stable (bisection on the
    spectral radius; a loop scheduled far below its load is unstable, above it is stable). For
    a share κ ∈ (0, 1) of that margin and a least ratio :math:`r_0` take the scheduled set
    :math:`S(m) = [a(m), \bar m]`, :math:`a(m) = \max(r_0 m,\ m - \kappa\,(m - \sigma(m)))`
    (:math:`r_0` keeps the light loads, whose σ is 0, off m̃ → 0). Let
    :math:`P(m) = T^\top (P_0 + s P_1) T \succ 0`, :math:`s = (m - m_{lo})/(m_{hi} - m_{lo})`,
    :math:`P(m) = L L^\top`, and

    .. math:: g(m) = \max_{v \in \{a(m),\ \bar m\}} \big\| L^\top A(v; m) L^{-\top} \big\|_2 < 1 .

    The norm is convex in v (a norm of an affine function), so :math:`g(m)` bounds the one-step
    gain in the :math:`P(m)`-norm for *every* :math:`\tilde m \in S(m)`, not only the two ends.
    Hence every schedule with :math:`\tilde m_n \in S(m)` — whatever its rate — gives
    :math:`\|x_n\|_{P(m)} \le g(m)^n \|x_0\|_{P(m)}` (exponential stability, decay g per period).
    No rate limit is needed for stability inside S(m); the limiter is a performance device.

    :math:`P_0, P_1` come from a semidefinite program (cvxpy with Clarabel): for the plant loads
    of an ``n_mass`` grid over the certified load range and the two ends of S(m),
    :math:`\begin{bmatrix}\lambda^2 P & A^\top P \\ P A & P\end{bmatrix} \succeq 0`,
    :math:`I \preceq P \preceq t I`, minimise t (T balances the state units). The SDP only
    proposes P; the certificate is the check of g(m) < 1 on a finer grid of ``n_verify`` plant
    loads (exact in m̃ by the convexity above, gridded in m and in the frozen p̄ levels).

Seal excursion
    At the seal the schedule starts at the prior's centre c, stays there for the estimator's
    hold-off (:math:`n_h` = round(``holdoff_s``/dt) samples), and the first estimates of a heavy
    object come out low, so for a few samples more the limiter may step down (by at most
    :math:`\delta_{down}` = ``rate_down_kg_s``·dt per sample) before it rises. For heavy loads
    those N samples lie below a(m), the heaviest even below σ(m). Any N samples with
    :math:`\tilde m \in [v_{lo}, \bar m]` cost at most

    .. math:: G = \max_m \Big(\max_{v \in \{v_{lo},\ \bar m\}}
              \big\|L^\top A(v; m) L^{-\top}\big\|_2\Big)^N

    (convexity again), so from the seal on :math:`\|x_n\|_{P} \le \max(G, 1)\, g^{\,n - N}
    \|x_0\|_P` for every schedule that is back in S(m) after its first N samples. That N and
    :math:`v_{lo}` hold is measured on the trials (benchmarks/schedule_rate.py), not proved.

Only the identified model and the controller are used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import scipy.linalg

from softarm.control.closed_loop import pbar_grid_bar, realised_closed_loop
from softarm.control.feedback import FeedbackConfig, LPVModelLike
from softarm.model.params import AXES, Axis

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LoopCertificate:
    """Certificate of one axis at one frozen p̄: P(m) = Tᵀ(P0 + s P1)T and the verified gains.

    ``gains[k]`` is g(m) at ``masses_kg[k]`` (module docstring); ``inf`` where P(m) is not
    positive definite or the SDP found no P.
    """

    axis: Axis
    pbar_bar: float
    masses_kg: tuple[float, ...]
    gains: tuple[float, ...]
    P0: Array | None = field(repr=False, default=None)
    P1: Array | None = field(repr=False, default=None)
    T: Array | None = field(repr=False, default=None)

    @property
    def worst_gain(self) -> float:
        """max g(m) over the verified plant loads (< 1: certified)."""
        return max(self.gains)

    def factor(self, mass_kg: float) -> Array:
        """L with L Lᵀ = P(m) (raises ``numpy.linalg.LinAlgError`` when P(m) is not ≻ 0)."""
        if self.P0 is None or self.P1 is None or self.T is None:
            raise ValueError("no Lyapunov matrix: the SDP was infeasible")
        lo, hi = self.masses_kg[0], self.masses_kg[-1]
        s = (mass_kg - lo) / (hi - lo) if hi > lo else 0.0
        P = self.T.T @ (self.P0 + s * self.P1) @ self.T
        return np.asarray(np.linalg.cholesky(0.5 * (P + P.T)), dtype=float)


@dataclass(frozen=True)
class ScheduleCertificate:
    """Result of :func:`certify_schedule`: S(m) = [a(m), ``upper_kg``],
    a(m) = max(r0 m, m − κ(m − σ(m))) with κ = ``under_share``, at the verified plant loads of
    ``loads_kg`` (``lower_kg[k]`` = a(m_k)) and every p̄ of ``loops``; the seal excursion of
    ``excursion_samples`` samples in [``excursion_low_kg``, ``upper_kg``] costs at most
    ``excursion_gain`` G; ``excursion_outside_from_kg`` is the lightest load whose S(m) does
    not contain ``excursion_low_kg`` (None: none)."""

    loads_kg: tuple[float, float]
    under_share: float
    upper_kg: float
    lower_kg: tuple[float, ...]
    loops: tuple[LoopCertificate, ...]
    excursion_low_kg: float
    excursion_samples: int
    excursion_gain: float
    excursion_outside_from_kg: float | None

    @property
    def decay(self) -> float:
        """Worst verified one-step gain g over all loops and loads."""
        return max(c.worst_gain for c in self.loops)

    @property
    def certified(self) -> bool:
        """g < 1 everywhere: every schedule in S(m) is exponentially stable."""
        return self.decay < 1.0


def _loop(
    model: LPVModelLike, cfg: FeedbackConfig, ax: Axis, pb: float, m: float, v: float
) -> Array:
    return realised_closed_loop(model, cfg, ax, pb, m, controller_mass_kg=v).A


def _rho(A: Array) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def frozen_floor(
    model: LPVModelLike,
    config: FeedbackConfig,
    mass_kg: float,
    pbar_levels: Sequence[float],
    tol_kg: float = 1e-4,
) -> float:
    """σ(m) [kg]: the lowest scheduled load ≥ 0 with every frozen loop (both axes, each p̄ of
    ``pbar_levels``) stable for plant load ``mass_kg`` (bisection to ``tol_kg``).

    Raises
    ------
    ValueError
        If a loop scheduled on its own load is not stable (nothing to certify).
    """

    def stable(v: float) -> bool:
        return all(
            _rho(_loop(model, config, ax, pb, mass_kg, v)) < 1.0
            for ax in AXES
            for pb in pbar_levels
        )

    if not stable(mass_kg):
        raise ValueError(f"the loop scheduled on its own load {mass_kg:.3f} kg is not stable")
    lo, hi = 0.0, mass_kg
    if stable(0.0):
        return 0.0
    while hi - lo > tol_kg:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if stable(mid) else (mid, hi)
    return hi


def scheduled_floor(
    model: LPVModelLike,
    config: FeedbackConfig,
    mass_kg: float,
    under_share: float,
    pbar_levels: Sequence[float],
    min_ratio: float = 0.5,
) -> float:
    """a(m) = max(r0 m, m − κ (m − σ(m))) [kg], κ = ``under_share`` ∈ (0, 1),
    r0 = ``min_ratio`` ∈ [0, 1) (module docstring)."""
    if not 0.0 < under_share < 1.0:
        raise ValueError(f"under_share must lie in (0, 1), got {under_share!r}")
    if not 0.0 <= min_ratio < 1.0:
        raise ValueError(f"min_ratio must lie in [0, 1), got {min_ratio!r}")
    sigma = frozen_floor(model, config, mass_kg, pbar_levels)
    return max(min_ratio * mass_kg, mass_kg - under_share * (mass_kg - sigma))


def _balance(A: Array) -> Array:
    """T with z = T x: the frozen loop's own Lyapunov norm at contraction (1 + ρ)/2 becomes |z|."""
    rho = _rho(A)
    g = 0.5 * (1.0 + rho) if rho < 1.0 else 1.0
    P = scipy.linalg.solve_discrete_lyapunov((A / g).T, np.eye(A.shape[0]))
    return np.asarray(np.linalg.cholesky(0.5 * (P + P.T)).T, dtype=float)


def _sdp(
    loops: Sequence[tuple[float, Sequence[Array]]], T: Array, decay: float
) -> tuple[Array, Array] | None:
    """P0, P1 of the LMIs at the given (s, [A at the two ends of S]) (module docstring)."""
    import warnings

    import cvxpy as cp

    n = T.shape[0]
    Ti = np.linalg.inv(T)
    P0, P1 = cp.Variable((n, n), symmetric=True), cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    cons = []
    for s, As in loops:
        P = P0 + s * P1
        cons += [P >> np.eye(n), P << t * np.eye(n)]
        for A in As:
            Ab = T @ A @ Ti
            cons.append(cp.bmat([[decay**2 * P, Ab.T @ P], [P @ Ab, P]]) >> 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "inaccurate" solutions: the verification decides
        try:
            cp.Problem(cp.Minimize(t), cons).solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return None
    if P0.value is None or P1.value is None:
        return None
    return np.asarray(P0.value), np.asarray(P1.value)


def _gain(L: Array, A: Array) -> float:
    return float(np.linalg.norm(L.T @ A @ np.linalg.inv(L.T), 2))


def certify_loop(
    model: LPVModelLike,
    config: FeedbackConfig,
    axis: Axis,
    pbar_bar: float,
    loads_kg: tuple[float, float],
    lower: Callable[[float], float],
    upper_kg: float,
    decay: float = 0.999,
    n_mass: int = 13,
    n_verify: int = 61,
) -> LoopCertificate:
    """The certificate of one axis at a frozen p̄ for S(m) = [``lower(m)``, ``upper_kg``]
    (module docstring): SDP on ``n_mass`` plant loads, g(m) verified on ``n_verify`` loads over
    ``loads_kg`` [kg]."""
    lo, hi = loads_kg
    if not 0.0 < lo <= hi < upper_kg:
        raise ValueError(f"need 0 < prior low <= high < upper_kg, got {loads_kg!r}, {upper_kg!r}")
    if not 0.0 < decay < 1.0:
        raise ValueError(f"decay must lie in (0, 1), got {decay!r}")
    mid = 0.5 * (lo + hi)
    T = _balance(_loop(model, config, axis, pbar_bar, mid, mid))
    span = hi - lo if hi > lo else 1.0

    def ends(m: float) -> tuple[Array, Array]:
        """A(a(m); m) and A(upper; m): the two ends of S(m)."""
        return (
            _loop(model, config, axis, pbar_bar, m, lower(m)),
            _loop(model, config, axis, pbar_bar, m, upper_kg),
        )

    grid = [((m - lo) / span, ends(float(m))) for m in np.linspace(lo, hi, n_mass)]
    verify = tuple(float(m) for m in np.linspace(lo, hi, n_verify))
    sol = _sdp(grid, T, decay)
    if sol is None:
        return LoopCertificate(axis, pbar_bar, verify, tuple(np.inf for _ in verify))
    cert = LoopCertificate(axis, pbar_bar, verify, (), sol[0], sol[1], T)
    gains = []
    for m in verify:
        try:
            L = cert.factor(m)
        except np.linalg.LinAlgError:
            gains.append(np.inf)
            continue
        gains.append(max(_gain(L, A) for A in ends(m)))
    return LoopCertificate(axis, pbar_bar, verify, tuple(gains), sol[0], sol[1], T)


def excursion_gain(
    model: LPVModelLike,
    config: FeedbackConfig,
    cert: LoopCertificate,
    low_kg: float,
    upper_kg: float,
    samples: int,
) -> float:
    """G of one loop (module docstring): the worst N-sample gain in the P(m)-norm over the
    verified loads for schedules in [``low_kg``, ``upper_kg``] (inf without a certificate)."""
    if not np.all(np.isfinite(cert.gains)):
        return np.inf
    worst = 0.0
    for m in cert.masses_kg:
        L = cert.factor(m)
        s = max(
            _gain(L, _loop(model, config, cert.axis, cert.pbar_bar, m, v))
            for v in (low_kg, upper_kg)
        )
        worst = max(worst, s**samples)
    return worst


def certify_schedule(
    model: LPVModelLike,
    config: FeedbackConfig,
    loads_kg: tuple[float, float],
    under_share: float,
    upper_kg: float,
    excursion: tuple[float, int],
    pbar_levels: Sequence[float] | None = None,
    decay: float = 0.999,
    n_mass: int = 13,
    n_verify: int = 61,
    min_ratio: float = 0.5,
) -> ScheduleCertificate:
    """Both axes at each p̄ of ``pbar_levels`` (default 3 over the model's range) for plant
    loads over ``loads_kg`` and S(m) = [a(m), ``upper_kg``]; ``excursion`` = (v_lo [kg], N):
    the seal's first N samples in [v_lo, ``upper_kg``] (module docstring)."""
    levels = pbar_grid_bar(model, 3) if pbar_levels is None else list(pbar_levels)
    floors: dict[float, float] = {}

    def lower(m: float) -> float:
        key = round(m, 12)
        if key not in floors:
            floors[key] = scheduled_floor(model, config, m, under_share, levels, min_ratio)
        return floors[key]

    loops = tuple(
        certify_loop(model, config, ax, pb, loads_kg, lower, upper_kg, decay, n_mass, n_verify)
        for ax in AXES
        for pb in levels
    )
    low, n = excursion
    G = max(excursion_gain(model, config, cert, low, upper_kg, n) for cert in loops)
    masses = loops[0].masses_kg
    outside = [m for m in masses if low < lower(m)]
    return ScheduleCertificate(
        (float(loads_kg[0]), float(loads_kg[1])),
        under_share,
        upper_kg,
        tuple(lower(m) for m in masses),
        loops,
        float(low),
        int(n),
        G,
        min(outside) if outside else None,
    )
