"""The lowest bellows' hand-over in the constrained update (``relinearise``).

Trial j swings Δp_α from +0.9 to −0.9 bar (β held at +0.3 bar): the lowest bellows hands over
from C to B (through A) as the return move does. The error asks for the swing earlier, so the
next trial's hand-over moves, and trial j's pieces of ξ are wrong around it. Checked against the
*stepped* allocation itself (ξ, :func:`softarm.allocation.xi`): the rate rows built about an
actuation's own pieces give exactly its bellows' changes; re-linearising never raises the cost,
ends with consistent pieces, and its predicted bellows rates (through ξ) respect the limits.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from tests.ilc.test_ilc_constrained import AXES, DT, N, loops

from softarm.allocation import xi
from softarm.ilc import ILCWeights, lifted_matrix
from softarm.ilc.constrained import ActuationLimits, ConstrainedNormOptimalILC
from softarm.ilc.constrained_rows import _rate_rows, active_pieces

PBAR = 1.0
FILL, VENT = 8.0, 3.0


def _handover_problem():  # type: ignore[no-untyped-def]
    t = np.arange(N) * DT
    s = np.clip((t - 0.4) / 0.5, 0, 1)
    ramp = 0.9 - 1.8 * (10 * s**3 - 15 * s**4 + 6 * s**5)  # min-jerk
    dp = {"alpha": ramp, "beta": np.full(N, 0.3)}
    s_e = np.clip((t - 0.3) / 0.5, 0, 1)
    e = {"alpha": -0.4 * np.sin(np.pi * s_e) ** 2, "beta": np.zeros(N)}  # "move earlier"
    u = {a: np.zeros(N) for a in AXES}
    w = ILCWeights.create(N, DT, 1.0, 0.02, 0.0)
    return u, e, dp, {a: w for a in AXES}


def _limits() -> ActuationLimits:
    return ActuationLimits(np.full(N, PBAR), 3.0, None, VENT, 0.0, DT, FILL)


def _cost(lp, u, e, corr, w) -> float:  # type: ignore[no-untyped-def]
    c = 0.0
    for a in AXES:
        d = corr[a] - u[a]
        r = e[a] - lifted_matrix(lp[a].angle, N) @ d
        c += 0.5 * (r @ (w[a].w_e.diag * r) + d @ (w[a].w_du.diag * d))
    return c


def test_rows_about_an_actuations_own_pieces_give_the_stepped_allocations_changes() -> None:
    lp = loops()
    _, _, dp, _ = _handover_problem()
    rng = np.random.default_rng(3)
    delta = {a: 0.05 * rng.normal(size=N) for a in AXES}
    c = ConstrainedNormOptimalILC(lp, _limits())
    pred = c.predict(dp, delta)
    # the stepped allocation's bellows changes of the predicted actuation
    f = np.vstack(xi(PBAR, pred["alpha"], pred["beta"])) - PBAR
    true_rise = np.diff(f, axis=1)
    rise_b, fall_b = _limits().bellows_rate_bounds(dp)
    eye = {a: sparse.csr_matrix(np.eye(N, 2 * N, i * N)) for i, a in enumerate(AXES)}  # δp_a
    rows, hi = _rate_rows(dp, eye, (rise_b, fall_b), active_pieces(pred))
    ddp = {a: pred[a] - dp[a] for a in AXES}
    # per bellows: 3 pieces × (rise rows, fall rows); slack = bound − (l_i p_k+1 − l_π p_k)
    for x in range(3):
        slack = np.array([h - r @ np.concatenate([ddp[a] for a in AXES])
                          for r, h in zip(rows[6 * x : 6 * x + 6], hi[6 * x : 6 * x + 6],
                                          strict=True)])  # fmt: skip
        # the tightest row of each sample is the true change of the stepped allocation
        assert np.allclose(slack[0::2].min(axis=0), rise_b[x] - true_rise[x], atol=1e-12)
        assert np.allclose(slack[1::2].min(axis=0), fall_b[x] + true_rise[x], atol=1e-12)
    assert np.any(active_pieces(pred) != active_pieces(dp))  # the hand-over did move


def test_relinearising_never_raises_the_cost_and_ends_consistent() -> None:
    lp = loops()
    u, e, dp, w = _handover_problem()
    one = ConstrainedNormOptimalILC(lp, _limits(), "piqp", tol=1e-10).update(u, e, dp, w)
    scp = ConstrainedNormOptimalILC(lp, _limits(), "piqp", tol=1e-10, relinearise=8)
    st = scp.update(u, e, dp, w)
    passes = st.info["relinearise_changed_pieces"]
    assert passes[0] > 0 and passes[-1] == 0  # the pieces moved, then settled
    c1, c2 = _cost(lp, u, e, one.corrections, w), _cost(lp, u, e, st.corrections, w)
    assert c2 <= c1 * (1 + 1e-7)
    # and here trial j's pieces were what held the update back: moving the hand-over with the
    # update cuts the cost by an order of magnitude (0.190 → 0.020 measured; asserted: half)
    assert c2 < 0.5 * c1
    pred = scp.predict(dp, {a: st.corrections[a] - u[a] for a in AXES})
    f = np.vstack(xi(PBAR, pred["alpha"], pred["beta"]))
    rate = np.diff(f, axis=1) / DT
    assert rate.max() <= FILL + 1e-6 and -rate.min() <= VENT + 1e-6
    # the same with the working-set solver (the default): same rows, same minimiser
    ws = ConstrainedNormOptimalILC(lp, _limits(), relinearise=8).update(u, e, dp, w)
    assert max(np.max(np.abs(ws.corrections[a] - st.corrections[a])) for a in AXES) < 1e-5
