r"""Data-driven correction of the lifted model from the trials (quasi-Newton ILC).

The norm-optimal update predicts the next error with the nominal lifted closed-loop map
:math:`P` (correction → angle, per axis): :math:`e^{j+1} = e^j - P(u^{j+1} - u^j)`. Where the
identified linear model is wrong (the 60° return swings at 375°/s), the update keeps asking for
the wrong change and the iterations jump around instead of converging. A quasi-Newton ILC
(Avrachenkov 1998; Lin, Owens & Hätönen 2006 on Newton-method ILC) corrects :math:`\hat P` from
each pair of trials: with :math:`\Delta u = u^j - u^{j-1}` and the measured output change
:math:`\Delta y = y^j - y^{j-1} = -(e^j - e^{j-1})` [rad] (same reference), the secant
residual is :math:`r = \Delta y - \hat P \Delta u`.

Update (causal Broyden / Schubert)
----------------------------------
The lifted map is causal (lower-triangular: output sample i depends on corrections
:math:`0..i`), and so must stay its correction. Row by row, the least change of
:math:`\hat P_i` over its causal support that meets the secant condition is

.. math::

    \hat P_{i,0..i} \leftarrow \hat P_{i,0..i}
        + \gamma\, \frac{r_i\, \Delta u_{0..i}^T}{\max(\|\Delta u_{0..i}\|^2,\ \mu \|\Delta u\|^2)},

with damping :math:`0 < \gamma \le 1` (``damping``; γ = 1 meets the secant exactly) and a row
floor μ (``row_floor``) so that a row whose causal past saw almost no change of the correction
does not turn noise into a large gain. Only samples usable in both trials (unmasked, not
guarded) take part; their residual elsewhere is 0.

Noise gate
----------
Both trials carry the non-repetitive error (per-sample σ, ``noise_rad``, measured as the spread
of repeats of one correction), so :math:`r` holds noise of about :math:`\sqrt2 \sigma` per
sample. The update is applied only when the predicted output change is well above it,
:math:`\|\hat P \Delta u\|_v \ge \kappa \sqrt{2 |v|}\, \sigma` (``snr`` κ, :math:`|v|` the
usable samples): a small step near convergence changes nothing of the model.

What the certificate still guarantees
-------------------------------------
Each corrected law :math:`(\hat Q, \hat L)` (the closed form with :math:`\hat P`) is kept only
when it is non-expansive on its own model, :math:`\sigma_{\max}(\hat Q - \hat L
\hat P) \le 1` (1 up to rounding in the directions the weights leave unexcited, contracting in
all others), and still converges on every plant of the certified set (``plants``),
:math:`\rho(\hat Q - \hat L P_t) < 1`; otherwise the update is rejected and the previous
:math:`\hat P` stays. Monotonicity on the whole certified set is not required: a plant that
the data show to lie outside that set (the reason for the correction) would otherwise never be
followed (on the synthetic case of the tests a 3× slower plant gives σ_max 1.3 on the nominal).
So every law used converges on each certified plant and is non-expansive (monotone) on the
data-corrected one, towards its own fixed point :math:`u^*(\hat P)`. While :math:`\hat P`
keeps changing the fixed point moves and the law switches, for which neither property alone
proves convergence; from the trial on which the gate stops the updates the usual certificate of
the final law holds. The constrained update uses the same :math:`\hat P` (the actuation map
:math:`G`, whose limits are re-measured every trial, is not corrected).

The correction uses only what the driver has: corrections, measured errors and their masks,
and the nominal model. Dense, O(N²) per update and O(N³ · plants) per check (N ≈ 140 for the
return: milliseconds).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from softarm.ilc.norm_optimal import NormOptimalILC
from softarm.ilc.weights import ILCWeights

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
MODES = ("none", "broyden")
SIGMA_TOL = 1e-9  # σ_max = 1 up to rounding in directions the weights leave unexcited


@dataclass(frozen=True)
class BroydenSettings:
    """Settings of :class:`LiftedModelUpdate` (module docstring).

    Attributes
    ----------
    noise_rad : float
        Per-sample non-repetitive σ of the angle [rad] (> 0).
    damping : float
        γ in (0, 1].
    snr : float
        Gate κ ≥ 0 (0: every update applied).
    row_floor : float
        μ in (0, 1].
    """

    noise_rad: float
    damping: float = 0.5
    snr: float = 3.0
    row_floor: float = 0.1

    def __post_init__(self) -> None:
        checks = {
            "noise_rad": self.noise_rad > 0 and np.isfinite(self.noise_rad),
            "damping": 0 < self.damping <= 1,
            "snr": self.snr >= 0,
            "row_floor": 0 < self.row_floor <= 1,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"BroydenSettings.{name} out of range: {getattr(self, name)!r}")


def causal_secant_step(
    P: FloatArray, du: FloatArray, r: FloatArray, damping: float, row_floor: float
) -> FloatArray:
    """The row-wise causal Broyden change of ``P`` for the step ``du`` and residual ``r``."""
    n = P.shape[0]
    c = np.tril(np.ones((n, n))) * du[None, :]  # row i: du_0..du_i
    den = np.maximum(np.sum(c**2, axis=1), row_floor * float(du @ du))
    return np.asarray(damping * (r / den)[:, None] * c, dtype=float)


def law_check(
    P_hat: FloatArray, weights: ILCWeights, plants: Mapping[str, FloatArray]
) -> tuple[float, float]:
    r"""The law with :math:`\hat P` on its own model and on ``plants``:
    :math:`\sigma_{\max}(\hat Q - \hat L \hat P)` and the largest spectral radius
    :math:`\rho(\hat Q - \hat L P_t)` over ``plants`` (0 without plants)."""
    Q, L = NormOptimalILC(P_hat, weights).learning_matrices()
    sigma = float(np.linalg.norm(Q - L @ P_hat, 2))
    rho = 0.0
    for P_t in plants.values():
        T = Q - L @ np.asarray(P_t, float)
        rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(T)))))
    return sigma, rho


class LiftedModelUpdate:
    r"""Per-axis lifted models :math:`\hat P_a` corrected from trial pairs (module docstring).

    Parameters
    ----------
    nominal : mapping axis -> ndarray (N, N)
        The nominal lifted maps the learning was built with.
    settings : BroydenSettings
        Damping, gate, row floor.
    plants : mapping axis -> mapping label -> ndarray (N, N), optional
        Certified plant set per axis; each corrected law must stay monotone on it.
    """

    def __init__(
        self,
        nominal: Mapping[str, npt.ArrayLike],
        settings: BroydenSettings,
        plants: Mapping[str, Mapping[str, FloatArray]] | None = None,
    ) -> None:
        self.nominal = {a: np.asarray(P, dtype=float) for a, P in nominal.items()}
        self.settings = settings
        self.plants = {a: dict(plants.get(a, {})) for a in self.nominal} if plants else {}
        self.P = {a: P.copy() for a, P in self.nominal.items()}
        self._prev: dict[str, tuple[FloatArray, FloatArray, BoolArray]] | None = None
        self._steps: list[dict[str, dict[str, list[float]]]] = []
        self._cache: dict[str, tuple[int, bytes, NormOptimalILC]] = {}

    def solver(self, axis: str, weights: ILCWeights) -> NormOptimalILC:
        """The closed form with the current :math:`\\hat P` of ``axis`` (cached)."""
        key = np.asarray(weights.w_du.matrix()).tobytes()
        hit = self._cache.get(axis)
        if hit is None or hit[0] != len(self._steps) or hit[1] != key:
            hit = (len(self._steps), key, NormOptimalILC(self.P[axis], weights))
            self._cache[axis] = hit
        return hit[2]

    def observe(
        self,
        u: Mapping[str, FloatArray],
        e: Mapping[str, FloatArray],
        keep: Mapping[str, BoolArray],
        weights: Mapping[str, ILCWeights],
    ) -> dict[str, Any]:
        """Take trial j (correction, masked error, usable samples) and correct :math:`\\hat P`
        from the pair (j−1, j). Returns notes for the trial record."""
        cur = {a: (np.asarray(u[a], float), np.asarray(e[a], float), np.asarray(keep[a], bool))
               for a in self.nominal}  # fmt: skip
        prev, self._prev = self._prev, cur
        if prev is None:
            return {"status": "first trial"}
        notes: dict[str, Any] = {}
        change: dict[str, dict[str, list[float]]] = {}
        for a, (ua, ea, ka) in cur.items():
            du = ua - prev[a][0]
            v = ka & prev[a][2]
            pred = np.where(v, self.P[a] @ du, 0.0)
            noise = max(float(np.sqrt(2.0 * v.sum())) * self.settings.noise_rad, 1e-300)
            snr = float(np.linalg.norm(pred)) / noise
            rec: dict[str, Any] = {"snr": snr}
            if float(du @ du) == 0.0 or snr < self.settings.snr:
                notes[a] = rec | {"applied": False, "reason": "below the noise gate"}
                continue
            r = np.where(v, -(ea - prev[a][1]) - self.P[a] @ du, 0.0)
            cand = self.P[a] + causal_secant_step(
                self.P[a], du, r, self.settings.damping, self.settings.row_floor
            )
            rec["residual_rel"] = float(np.linalg.norm(r)) / max(
                float(np.linalg.norm(pred)), 1e-300
            )
            sig, rho = law_check(cand, weights[a], self.plants.get(a, {}))
            rec |= {"sigma_max_own": sig, "rho_max_certified": rho}
            if not (sig <= 1.0 + SIGMA_TOL and rho < 1.0):
                notes[a] = rec | {"applied": False, "reason": "law not certified"}
                continue
            self.P[a] = cand
            change[a] = {"du": du.tolist(), "r": r.tolist()}
            notes[a] = rec | {"applied": True}
        if change:
            self._steps.append(change)
        notes["model_updates"] = len(self._steps)
        return notes

    def state(self) -> dict[str, Any]:
        """JSON-ready state (the applied steps and the last trial) for a resumed run."""
        prev = None
        if self._prev is not None:
            prev = {a: [x.tolist() for x in t] for a, t in self._prev.items()}
        return {"steps": self._steps, "previous": prev}

    def load(self, state: Mapping[str, Any] | None) -> None:
        """Rebuild :math:`\\hat P` from :meth:`state` (replays the applied steps)."""
        self.P = {a: P.copy() for a, P in self.nominal.items()}
        self._steps, self._prev, self._cache = [], None, {}
        if not state:
            return
        s = self.settings
        for step in state["steps"]:
            for a, ch in step.items():
                du, r = np.asarray(ch["du"], float), np.asarray(ch["r"], float)
                self.P[a] = self.P[a] + causal_secant_step(self.P[a], du, r, s.damping, s.row_floor)
            self._steps.append(step)
        if state.get("previous") is not None:
            self._prev = {
                a: (np.asarray(t[0], float), np.asarray(t[1], float), np.asarray(t[2], bool))
                for a, t in state["previous"].items()
            }
