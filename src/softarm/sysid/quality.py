r"""Identification quality gate: ``ok``, ``warn`` or ``fail``, with the reasons.

The plausibility gate (:mod:`softarm.model.plausibility`) refuses models that cannot describe an
arm. This gate sits above it and judges whether the *data* determined the model:

* **model-error floor ε** (per axis, :mod:`softarm.sysid.levels`). ε is by construction the
  relative misfit *beyond the measurement noise*: it is 0 when the residuals are consistent with the
  estimator's variances, else the relative error per point that makes χ²/ν = 1. A threshold in units
  of the noise would therefore flag every precise recording of a real arm; what matters is what
  the model's users tolerate. The largest of K relative errors of RMS ε is about
  :math:`\varepsilon\sqrt{\ln K}` for Gaussian residuals (2.1 ε for the ~100 points of a
  5-level identification; 2.9 ε was seen at the twin's hold-out). A multiplicative error
  :math:`|\Delta|` moves the loop phase by up to :math:`\arcsin|\Delta|`, and the robust stability
  and the learning's monotone convergence are lost where :math:`|\Delta|` reaches 1 (below the
  crossover the complementary sensitivity is ≈ 1). Hence **warn** at ε ≥ :data:`EPS_WARN` = 0.15
  (largest errors 0.3–0.45: up to 17–27° of the phase margin, about half of a 45–60° margin) and
  **fail** at ε ≥ :data:`EPS_FAIL` = 0.35 (largest errors 0.7–1: the model no longer tells the
  direction of a correction at some fitted frequency). The default twin gives ε ≈ 0.07.
* **parameters at a bound** of the output-error fit (:data:`softarm.sysid.fit.DEFAULT_BOUNDS`,
  within a factor :data:`BOUND_FACTOR`): T at its lower bound means the data show no actuator lag
  (the model is effectively second order) — **warn**, with the advice to fix T; η, d or k at a
  bound is a fit that ran away — **fail**.
* **ambiguous fit** (three real poles: the lag cannot be told from the mechanics) — **warn**
  unless a fixed or prior T chose the assignment.
* **parameters not determined**: a relative standard deviation of η, d or k above
  :data:`REL_STD_WARN` at a level — **warn**.
* **p̄ dependence the data do not support**: a polynomial of degree q ≥ 1 whose non-constant
  coefficients are jointly not different from 0 — :math:`c^\top \Sigma^{-1} c` (Birge-scaled
  covariance of :mod:`softarm.sysid.lpv_fit`) below the χ²_q quantile at 1 − :data:`P_SUPPORT`,
  about 2σ; the test of "one constant" does not depend on where p̄ is counted from — while the
  polynomial swings by more than :data:`SWING_REL` over the span — **warn**
  (degree 0, a model without p̄ dependence, is allowed:
  ``experiments.identification.max_degree=0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from softarm.model.lpv import PARAM_UNITS
from softarm.model.params import AXES
from softarm.sysid.fit import DEFAULT_BOUNDS

if TYPE_CHECKING:
    from softarm.sysid.pipeline import IdentificationResult

EPS_WARN = 0.15
"""Model-error floor ε from which the fit warns (reasoning in the module docstring)."""
EPS_FAIL = 0.35
"""Model-error floor ε from which the fit fails."""
BOUND_FACTOR = 10.0
"""A parameter within this factor of a fit bound (1e-9 or 1e9 in SI units) is at the bound."""
REL_STD_WARN = 0.5
"""Relative standard deviation of η, d or k above which the data did not determine it."""
P_SUPPORT = 0.05
"""A polynomial's non-constant coefficients must differ from 0 at this level (about 2σ)."""
SWING_REL = 0.05
"""Relative swing (max − min over mean) over the fitted p̄ span above which an unsupported p̄
dependence matters: a 5 % change of k, d or η moves the response near the resonance by about as
much, more than a good recording's 1-2 % accuracy; a smaller swing is harmless."""
Verdict = Literal["ok", "warn", "fail"]
_RANK: dict[str, int] = {"ok": 0, "warn": 1, "fail": 2}


@dataclass(frozen=True)
class Quality:
    """The verdict and its reasons (each ``(level, message)``, level ``warn`` or ``fail``)."""

    verdict: Verdict
    reasons: tuple[tuple[Verdict, str], ...]

    def as_dict(self) -> dict[str, Any]:
        """``{"verdict": ..., "reasons": [...], "levels": [...]}`` for ``metrics.json``."""
        return {
            "verdict": self.verdict,
            "reasons": [m for _, m in self.reasons],
            "levels": [lv for lv, _ in self.reasons],
        }

    @property
    def first_failure(self) -> str | None:
        """The first ``fail`` reason, if any."""
        return next((m for lv, m in self.reasons if lv == "fail"), None)


def assess(result: IdentificationResult, *, T_stated: bool = False) -> Quality:
    """Judge an identification (module docstring); ``T_stated``: T was fixed or had a prior."""
    reasons: list[tuple[Verdict, str]] = []
    for ax in AXES:
        eps = float(result.summary.get(ax, {}).get("model_error_rel", 0.0))
        if eps >= EPS_WARN:
            lv: Verdict = "fail" if eps >= EPS_FAIL else "warn"
            lim = EPS_FAIL if lv == "fail" else EPS_WARN
            reasons.append((lv, f"{ax}: model-error floor {eps:.3g} >= {lim:g}: the structure "
                                "does not follow the data (check the data, the band, the "
                                "timing keys)"))  # fmt: skip
        reasons += _level_reasons(result, ax, T_stated)
        reasons += _pbar_reasons(result, ax)
    verdict: Verdict = max((lv for lv, _ in reasons), key=_RANK.__getitem__, default="ok")
    return Quality(verdict, tuple(reasons))


def _level_reasons(
    result: IdentificationResult, ax: str, T_stated: bool
) -> list[tuple[Verdict, str]]:
    out: list[tuple[Verdict, str]] = []
    lo, hi = DEFAULT_BOUNDS
    ambiguous = []
    for pb, fit in sorted(result.fits[ax].items()):  # type: ignore[index]
        std = fit.std
        for name in PARAM_UNITS:
            v = float(getattr(fit.params, name))
            at_lo, at_hi = v <= lo * BOUND_FACTOR, v >= hi / BOUND_FACTOR
            if name == "T" and at_lo and not T_stated:
                out.append(("warn", f"{ax}: T = {v:.3g} s at p̄ = {pb:g} bar is at its lower bound: "
                                    "the data show no actuator lag; fix it with "
                                    "experiments.identification.T_fixed_s"))  # fmt: skip
            elif name != "T" and (at_lo or at_hi):
                out.append(("fail", f"{ax}: {name} = {v:.3g} at p̄ = {pb:g} bar is at a bound "
                                    f"[{lo:g}, {hi:g}] of the fit"))  # fmt: skip
            elif name != "T" and float(getattr(std, name)) > REL_STD_WARN * v:
                rel = float(getattr(std, name)) / v
                msg = f"{ax}: {name} at p̄ = {pb:g} bar is not determined by the data"
                out.append(("warn", f"{msg} (relative std {rel:.2g} > {REL_STD_WARN:g})"))
        if fit.ambiguous:
            ambiguous.append(f"{pb:g}")
    if ambiguous:
        out.append(("warn", f"{ax}: ambiguous (overdamped) fit at p̄ = {', '.join(ambiguous)} "
                            "bar: three real poles, T taken as the fastest; state "
                            "experiments.identification.T_prior_s or T_fixed_s"))  # fmt: skip
    return out


def _pbar_reasons(result: IdentificationResult, ax: str) -> list[tuple[Verdict, str]]:
    polys = result.polyfits.get(ax, {})  # type: ignore[call-overload]
    levels = sorted(result.fits[ax])  # type: ignore[index]
    out: list[tuple[Verdict, str]] = []
    if len(levels) < 2:
        return out
    from scipy.stats import chi2

    for name, pf in polys.items():
        if pf.degree < 1:
            continue
        c, cov = pf.coeffs[1:], pf.cov[1:, 1:]
        stat = float(c @ np.linalg.pinv(cov) @ c)
        p_value = float(chi2.sf(stat, pf.degree))
        grid = np.polynomial.polynomial.polyval(np.linspace(levels[0], levels[-1], 101), pf.coeffs)
        swing = float(np.ptp(grid) / np.mean(np.abs(grid)))
        if p_value > P_SUPPORT and swing > SWING_REL:
            what = f"{ax}.{name}: the p̄ dependence (degree {pf.degree}, a swing of {swing:.0%})"
            why = f"p = {p_value:.2g} > {P_SUPPORT:g} that {levels[0]:g}-{levels[-1]:g} bar"
            out.append(("warn", f"{what} is not significant ({why} are one constant): the data "
                                "do not support it (set experiments.identification.max_degree=0, "
                                "or measure more levels)"))  # fmt: skip
    return out
