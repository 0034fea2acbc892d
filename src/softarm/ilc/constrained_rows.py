r"""The actuation limits of constrained ILC as linear rows in the predicted actuation change.

Shared by every solver of :mod:`softarm.ilc.constrained` (the sparse QP and the working-set
method of :mod:`softarm.ilc.workset`), so that both solve over exactly the same feasible set.
The rows (derived in :mod:`softarm.ilc.constrained`) are written in two coordinate vectors of
the axes in ``axes`` order, each of length :math:`n_{ax} N`:

* the actuation change :math:`\delta p = [\delta p_{a_0,0..N-1}, \delta p_{a_1,0..N-1}, \dots]`
  [bar], with :math:`\delta p_a = G_a \Delta_a`;
* the correction change :math:`\Delta = [\Delta_{a_0}, \Delta_{a_1}, \dots]` [rad].

Row :math:`i` reads :math:`lo_i \le (R_p \delta p + R_d \Delta)_i \le hi_i`
(:class:`ConstraintRows`); one-sided rows have :math:`lo_i = -\infty`.

With the per-trial gain normalisation (:mod:`softarm.control.trial_gain`, :class:`GainScaling`)
the next trial commands, from its switch sample :math:`s` on,

.. math::

    \Delta p^{cmd}_k = (1 + g)\,\Delta p_k - g\,\Delta p_s, \qquad |g| \le r,

with :math:`\Delta p` the controller's output, which the rows then predict. The command is
linear in :math:`\Delta p` for each g and every row is linear in the command, so the rows of
:math:`g = +r` and :math:`g = -r` hold the limits for every :math:`|g| \le r`; the rows of the
second g before :math:`s` equal the first's and are not repeated. (For the rate rows this needs
one bounding piece of ξ per bellows and sample for both factors: the rise
:math:`f_X(\cdot_{k+1}) - f_X(\cdot_k)` is a difference of convex functions of g, so rows whose
pieces followed each g's own command did not bound the factors in between.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import sparse

from softarm.model.valve_rates import ValveRates

FloatArray = npt.NDArray[np.float64]


class ConstrainedSolveError(RuntimeError):
    """The constrained update found no solution (infeasible limits or solver failure)."""


_R3 = math.sqrt(3.0)
#: Pairwise bellows differences (AB, BC, CA) from (Δp_α, Δp_β), eq. (7) of the paper inverted.
PAIRWISE = np.array([[-1.0 / _R3, -1.0], [2.0 / _R3, 0.0], [-1.0 / _R3, 1.0]])
PAIR_AXES = ("alpha", "beta")
PIECES_AXES = PAIR_AXES


#: Pieces of f_X = p_X − p̄ = max_i l_i·(Δp_α, Δp_β) per bellows A, B, C: 0, p_X−p_Y, p_X−p_Z.
PIECES = np.array(
    [
        [[0.0, 0.0], PAIRWISE[0], -PAIRWISE[2]],  # A: 0, AB, AC
        [[0.0, 0.0], PAIRWISE[1], -PAIRWISE[0]],  # B: 0, BC, BA
        [[0.0, 0.0], PAIRWISE[2], -PAIRWISE[1]],  # C: 0, CA, CB
    ]
)


def active_pieces(dp: Mapping[str, FloatArray]) -> npt.NDArray[np.intp]:
    """Index of the active piece of ξ per bellows and sample (0: at p̄), shape (3, N)."""
    v = np.vstack([np.asarray(dp[a], float) for a in PAIR_AXES])
    return np.asarray(np.argmax(PIECES @ v, axis=1), dtype=np.intp)


def bellows_above_pbar(dp_alpha: npt.ArrayLike, dp_beta: npt.ArrayLike) -> FloatArray:
    r""":math:`f_X = p_X - \bar p` [bar] of the three bellows, shape (3, N) (equals ξ)."""
    v = np.vstack([np.asarray(dp_alpha, float), np.asarray(dp_beta, float)])
    return np.asarray(np.max(PIECES @ v, axis=1), dtype=float)


@dataclass(frozen=True)
class GainScaling:
    r"""The next trial's gain normalisation (module docstring): from sample ``switch`` of the
    horizon on, the command is :math:`(1 + g)\Delta p_k - g\Delta p_{switch}`, :math:`|g| \le`
    ``max_rel`` (``control.trial_gain_max_rel``)."""

    switch: int
    max_rel: float

    def __post_init__(self) -> None:
        if self.switch < 0 or not (0.0 < self.max_rel <= 0.5):
            raise ValueError(
                f"GainScaling: switch must be >= 0 and max_rel in (0, 0.5], got "
                f"{self.switch}, {self.max_rel}"
            )

    def matrix(self, n: int, g: float) -> sparse.csr_matrix:
        """The map (n, n) from the controller's output to the command for the factor g."""
        s = self.switch
        if s >= n:
            return sparse.identity(n, format="csr")
        diag = np.ones(n)
        diag[s + 1 :] = 1.0 + g
        k = np.arange(s + 1, n)
        rows = np.concatenate([np.arange(n), k])
        cols = np.concatenate([np.arange(n), np.full(k.size, s)])
        vals = np.concatenate([diag, np.full(k.size, -g)])
        return sparse.csr_matrix((vals, (rows, cols)), shape=(n, n))

    def commands(self, dp: Mapping[str, FloatArray], g: float) -> dict[str, FloatArray]:
        """The command [bar] for the controller's output ``dp`` [bar] and the factor g
        (:meth:`matrix` applied to each axis)."""
        return {
            a: np.asarray(self.matrix(len(v), g) @ np.asarray(v, dtype=float), dtype=float)
            for a, v in dp.items()
        }


@dataclass(frozen=True)
class ActuationLimits:
    r"""Limits of the actuation along a trajectory of N samples.

    Attributes
    ----------
    pbar_bar : ndarray, shape (N,)
        p̄ at samples 0..N-1 [bar].
    p_max_bar : float or None
        Highest bellows pressure [bar] (None: no pressure limit).
    dp_limit_bar : float or None
        Controller output limit :math:`|\Delta p_a|` [bar] (None: none).
    rate_max_bar_s : float or None
        Valve-flow limit on a bellows pressure *falling* (venting) [bar/s] (None: none).
    margin_bar : float
        Back-off from ``p_max_bar`` and ``dp_limit_bar`` for the model error [bar].
    dt_s : float
        Sample time [s].
    fill_rate_max_bar_s : float or None
        Limit on a bellows pressure *rising* (filling) [bar/s]; None: ``rate_max_bar_s``.
    valve : ValveRates or None
        Identified rate limits per bellows as functions of its pressure level
        (:mod:`softarm.model.valve_rates`); when given they replace the two constants. Each
        bellows' limit over the interval [k, k+1] is evaluated at the mean of its levels
        :math:`\bar p + f_X(\Delta p)` at k and k+1 of the actuation the rows are built from
        (trial j's; :meth:`bellows_rate_bounds`).
    gain_scaling : GainScaling or None
        The next trial's gain normalisation; the actuation of the rows is then the
        controller's output and the limits hold for the command of every factor (module
        docstring).
    """

    pbar_bar: FloatArray
    p_max_bar: float | None
    dp_limit_bar: float | None
    rate_max_bar_s: float | None
    margin_bar: float = 0.0
    dt_s: float = 0.02
    fill_rate_max_bar_s: float | None = None
    valve: ValveRates | None = None
    gain_scaling: GainScaling | None = None

    def __post_init__(self) -> None:
        pb = np.asarray(self.pbar_bar, dtype=float).reshape(-1)
        object.__setattr__(self, "pbar_bar", pb)
        if self.p_max_bar is not None and np.any(self.p_max_bar - pb - self.margin_bar <= 0):
            raise ValueError("p_max_bar - margin_bar must exceed p̄ at every sample")
        # p̄ rising is limited by the filling rate, p̄ falling by the venting rate (the lowest
        # bellows follows p̄ and has nothing else to give)
        fill, vent = self.fill_rate_max_bar_s, self.rate_max_bar_s
        if self.valve is not None:
            top = float(pb.max()) if self.p_max_bar is None else self.p_max_bar
            fill, vent = (self.valve.min_rate(d, float(pb.min()), top) for d in ("fill", "vent"))
        step = np.diff(pb)
        for name, rate, moves in (("filling", fill, step), ("venting", vent, -step)):
            if rate is not None and np.any(rate * self.dt_s <= moves):
                raise ValueError(
                    f"the valve {name} rate limit ({rate:g} bar/s) is below the p̄ rate of the "
                    f"trajectory itself ({float(np.max(moves)) / self.dt_s:g} bar/s)"
                )
        for name in ("dp_limit_bar", "rate_max_bar_s", "fill_rate_max_bar_s"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"{name} must be > 0 or None, got {v!r}")
        if self.margin_bar < 0:
            raise ValueError(f"margin_bar must be >= 0, got {self.margin_bar}")

    @property
    def n(self) -> int:
        """Horizon."""
        return int(self.pbar_bar.size)

    def level_bound(self) -> FloatArray | None:
        r""":math:`p_{max} - \bar p_k - \text{margin}` [bar]: bound of
        :math:`\|S\Delta p_k\|_\infty`."""
        if self.p_max_bar is None:
            return None
        return np.asarray(self.p_max_bar - self.pbar_bar - self.margin_bar, dtype=float)

    def rate_bounds(self) -> tuple[FloatArray, FloatArray] | None:
        r"""Bounds [bar] (length N-1) on :math:`f_{X,k+1} - f_{X,k}` (rise) and its negative.

        :math:`\dot p_{fill} T_s - (\bar p_{k+1} - \bar p_k)` and
        :math:`\dot p_{vent} T_s + (\bar p_{k+1} - \bar p_k)`.
        """
        if self.rate_max_bar_s is None:
            return None
        fill = self.rate_max_bar_s if self.fill_rate_max_bar_s is None else self.fill_rate_max_bar_s
        dpb = np.diff(self.pbar_bar)
        return fill * self.dt_s - dpb, self.rate_max_bar_s * self.dt_s + dpb

    def bellows_rate_bounds(
        self, dp: Mapping[str, FloatArray]
    ) -> tuple[FloatArray, FloatArray] | None:
        r"""Per-bellows bounds [bar], shape (3, N-1), on :math:`f_{X,k+1} - f_{X,k}` and its
        negative: :meth:`rate_bounds` for every bellows, or with ``valve`` the identified limits
        at the levels of the actuation ``dp`` [bar] (class docstring)."""
        if self.valve is None:
            rb = self.rate_bounds()
            if rb is None:
                return None
            return (np.broadcast_to(rb[0], (3, rb[0].size)),
                    np.broadcast_to(rb[1], (3, rb[1].size)))  # fmt: skip
        level = self.pbar_bar[None, :] + bellows_above_pbar(dp[PAIR_AXES[0]], dp[PAIR_AXES[1]])
        mid = 0.5 * (level[:, 1:] + level[:, :-1])
        dpb = np.diff(self.pbar_bar)[None, :]
        fill = self.valve.rates("fill", mid) * self.dt_s - dpb
        vent = self.valve.rates("vent", mid) * self.dt_s + dpb
        return fill, vent

    def violation(self, dp: Mapping[str, FloatArray]) -> dict[str, float]:
        """Largest excess [bar] of each limit by an actuation ``dp`` (≤ 0: satisfied); with
        ``gain_scaling``, by the commands of both extreme factors (exact for the Δp and
        pressure limits; the rate limit may be exceeded for a factor in between, which the
        rows bound)."""
        if self.gain_scaling is None:
            return self._violation(dp)
        r = self.gain_scaling.max_rel
        both = [self._violation(self.gain_scaling.commands(dp, g)) for g in (r, -r)]
        return {k: max(v[k] for v in both) for k in both[0]}

    def _violation(self, dp: Mapping[str, FloatArray]) -> dict[str, float]:
        out: dict[str, float] = {}
        if self.dp_limit_bar is not None:
            lim = self.dp_limit_bar - self.margin_bar
            out["dp_limit"] = max(float(np.max(np.abs(v))) - lim for v in dp.values())
        if all(a in dp for a in PAIR_AXES):
            d = PAIRWISE @ np.vstack([dp[a] for a in PAIR_AXES])  # (3, N)
            lvl, rate = self.level_bound(), self.bellows_rate_bounds(dp)
            if lvl is not None:
                out["pressure"] = float(np.max(np.abs(d) - lvl[None, :]))
            if rate is not None:
                f = bellows_above_pbar(dp[PAIR_AXES[0]], dp[PAIR_AXES[1]])  # (3, N)
                rise = np.diff(f, axis=1)
                out["rate"] = float(max(np.max(rise - rate[0]), np.max(-rise - rate[1])))
        return out


@dataclass(frozen=True)
class ConstraintRows:
    r"""All limit rows :math:`lo \le R_p\,\delta p + R_d\,\Delta \le hi` (module docstring).

    Attributes
    ----------
    R_p : scipy.sparse.csr_matrix, shape (m, n_ax N)
        Coefficients of the actuation change [bar/bar].
    R_d : scipy.sparse.csr_matrix, shape (m, n_ax N)
        Coefficients of the correction change (the clamp rows) [1].
    lo, hi : ndarray, shape (m,)
        Bounds [bar for the actuation rows, rad for the clamp rows]; ``lo`` may be −inf.
    axes : tuple of str
        Axis order of the coordinate blocks.
    """

    R_p: sparse.csr_matrix
    R_d: sparse.csr_matrix
    lo: FloatArray
    hi: FloatArray
    axes: tuple[str, ...]

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.lo.size)

    def sample(self) -> npt.NDArray[np.intp]:
        """Latest sample each row involves (its place in time, for the working set)."""
        n = self.R_p.shape[1] // len(self.axes)
        return np.maximum(_last_sample(self.R_p, n), _last_sample(self.R_d, n))


def constraint_rows(
    limits: ActuationLimits,
    dp: Mapping[str, FloatArray],
    axes: Sequence[str],
    u: Mapping[str, FloatArray] | None = None,
    bound: float | None = None,
    pieces_at: Mapping[str, FloatArray] | None = None,
) -> ConstraintRows:
    r"""The Δp, pressure, rate and clamp rows of trial j's actuation ``dp`` [bar].

    ``u`` [rad] and ``bound`` [rad] give the clamp :math:`|u_a + \Delta_a| \le` bound. Empty rows
    (e.g. the piece 0 after the piece 0) are dropped when 0 lies within their bounds.
    ``pieces_at`` [bar]: the actuation whose active pieces of ξ bound the rate rows' other
    sample (default ``dp``, trial j's); any choice gives sufficient rows, the predicted next
    actuation gives rows that are exact there (:func:`active_pieces`, the hand-over of the
    lowest bellows as the next trial will have it).
    """
    axes = tuple(axes)
    n = limits.n
    width = len(axes) * n
    sel = {
        a: sparse.csr_matrix((np.ones(n), (np.arange(n), i * n + np.arange(n))), shape=(n, width))
        for i, a in enumerate(axes)
    }
    rows, lo, hi = _scaled_limit_rows(limits, dp, sel, dp if pieces_at is None else pieces_at)
    m_p = sum(r.shape[0] for r in rows)
    drows = []
    if bound is not None:
        if u is None:
            raise ValueError("the clamp rows need the correction u")
        for a in axes:
            drows.append(sel[a])
            lo.append(-bound - np.asarray(u[a], float))
            hi.append(bound - np.asarray(u[a], float))
    m_d = sum(r.shape[0] for r in drows)
    R_p = sparse.vstack([*rows, sparse.csr_matrix((m_d, width))], format="csr")
    R_d = sparse.vstack([sparse.csr_matrix((m_p, width)), *drows], format="csr")
    lo_a = np.concatenate(lo) if lo else np.zeros(0)
    hi_a = np.concatenate(hi) if hi else np.zeros(0)
    touched = (np.diff(R_p.indptr) > 0) | (np.diff(R_d.indptr) > 0)
    keep = np.flatnonzero(touched | (lo_a > 0) | (hi_a < 0))
    return ConstraintRows(R_p[keep], R_d[keep], lo_a[keep], hi_a[keep], axes)


def _scaled_limit_rows(
    limits: ActuationLimits,
    dp: Mapping[str, FloatArray],
    sel: Mapping[str, sparse.csr_matrix],
    pieces_at: Mapping[str, FloatArray],
) -> tuple[list[sparse.csr_matrix], list[FloatArray], list[FloatArray]]:
    """:func:`_limit_rows` of the command: as is without ``gain_scaling``, else for both
    extreme factors (module docstring), the second's rows from the switch on only."""
    gs = limits.gain_scaling
    if gs is None:
        return _limit_rows(limits, dp, sel, pieces_at)
    n = limits.n
    rows: list[sparse.csr_matrix] = []
    lo: list[FloatArray] = []
    hi: list[FloatArray] = []
    for i, g in enumerate((gs.max_rel, -gs.max_rel)):
        t = gs.matrix(n, g)
        # one bounding piece per bellows and sample for both factors: each row is then linear
        # in g, so the rows of ±r hold for every |g| <= r
        r_g, lo_g, hi_g = _limit_rows(
            limits, gs.commands(dp, g), {a: t @ m for a, m in sel.items()}, pieces_at
        )
        for r, a, b in zip(r_g, lo_g, hi_g, strict=True):
            if i == 1:  # before the switch the rows of both factors are the same
                last = _last_sample(r, n)
                keep = np.flatnonzero(last > gs.switch)  # at s the command is Δp_s for all g
                r, a, b = r[keep], a[keep], b[keep]
            rows.append(r)
            lo.append(a)
            hi.append(b)
    return rows, lo, hi


def _last_sample(r: sparse.csr_matrix, n: int) -> npt.NDArray[np.intp]:
    """Latest sample each row of ``r`` involves (-1: none)."""
    r = sparse.csr_matrix(r)
    t = np.full(r.shape[0], -1, dtype=np.intp)
    filled = np.flatnonzero(np.diff(r.indptr) > 0)
    if filled.size:
        t[filled] = np.maximum.reduceat(r.indices % n, r.indptr[filled])
    return t


def _limit_rows(
    limits: ActuationLimits,
    dp: Mapping[str, FloatArray],
    ddp: Mapping[str, sparse.csr_matrix],
    pieces_at: Mapping[str, FloatArray],
) -> tuple[list[sparse.csr_matrix], list[FloatArray], list[FloatArray]]:
    """Two-sided rows (matrix, lower, upper) of the Δp, pressure and rate limits."""
    rows: list[sparse.csr_matrix] = []
    lo: list[FloatArray] = []
    hi: list[FloatArray] = []
    if limits.dp_limit_bar is not None:
        lim = limits.dp_limit_bar - limits.margin_bar
        for a, g in ddp.items():
            rows.append(g)
            lo.append(-lim - dp[a])
            hi.append(lim - dp[a])
    if not all(a in ddp for a in PAIR_AXES):
        return rows, lo, hi
    lvl = limits.level_bound()
    if lvl is not None:
        for s in PAIRWISE:
            rows.append(s[0] * ddp["alpha"] + s[1] * ddp["beta"])
            d0 = s[0] * dp["alpha"] + s[1] * dp["beta"]
            lo.append(-lvl - d0)
            hi.append(lvl - d0)
    rate = limits.bellows_rate_bounds(dp)
    if rate is not None:
        r_rows, r_hi = _rate_rows(dp, ddp, rate, active_pieces(pieces_at))
        rows += r_rows
        hi += r_hi
        lo += [np.full(h.size, -np.inf) for h in r_hi]
    return rows, lo, hi


def _rate_rows(
    dp: Mapping[str, FloatArray],
    ddp: Mapping[str, sparse.csr_matrix],
    rate: tuple[FloatArray, FloatArray],
    active: npt.NDArray[np.intp],
) -> tuple[list[sparse.csr_matrix], list[FloatArray]]:
    """One-sided rows of the per-bellows fill and vent limits (module docstring); ``rate``:
    the bounds of :meth:`ActuationLimits.bellows_rate_bounds`, shape (3, N-1) each;
    ``active``: the piece of each bellows that bounds the other sample, shape (3, N)."""
    a, b = PAIR_AXES
    n = dp[a].size
    cur = sparse.eye(n - 1, n, 0, format="csr")
    nxt = sparse.eye(n - 1, n, 1, format="csr")
    v = np.vstack([dp[a], dp[b]])  # (2, N)
    rows: list[sparse.csr_matrix] = []
    hi: list[FloatArray] = []
    for x, pieces in enumerate(PIECES):  # one bellows
        act = pieces[active[x]]  # (N, 2): the bounding piece (trial j's, or the prediction's)
        lin = {ax: sparse.diags(act[:, i]) @ ddp[ax] for i, ax in enumerate(PIECES_AXES)}
        f0 = np.einsum("kc,ck->k", act, v)  # l_π·Δp^j per sample
        for piece in pieces:
            g_i = piece[0] * ddp[a] + piece[1] * ddp[b]
            l_i = piece @ v
            # rise: l_i Δp_{k+1} - l_π(k) Δp_k <= fill bound
            rows.append(nxt @ g_i - cur @ (lin[a] + lin[b]))
            hi.append(rate[0][x] - (l_i[1:] - f0[:-1]))
            # fall: l_i Δp_k - l_π(k+1) Δp_{k+1} <= vent bound
            rows.append(cur @ g_i - nxt @ (lin[a] + lin[b]))
            hi.append(rate[1][x] - (l_i[:-1] - f0[1:]))
    return rows, hi
