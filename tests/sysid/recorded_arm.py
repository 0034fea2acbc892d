"""An independent generator of recorded stepped-sine CSV files (not the twin, not FakeBackend).

The arm is the paper's structure per axis, G(s) = η / ((T s + 1)(J s² + d s + k)), with k (and η)
depending on p̄. It is simulated exactly in continuous time, with numpy and scipy only (nothing of
softarm):

* continuous input (no hold): the response to ``u(t) = a sin(ω t)`` from rest is the steady state
  ``Re[(iωI - A)⁻¹ B a e^{iωt}]``-type phasor solution plus the free response of the initial
  mismatch, propagated with the exact transition matrix ``expm(A h)``;
* held input: the controller samples the sine at the hold rate and holds it; the staircase is
  constant on the logging grid (the logging rate is a multiple of the hold rate), so
  ``scipy.signal.lsim(..., interp=False)`` on that grid is exact.

Every segment starts at rest after a pause (a gap in time in the file), as the stepped sine rests
at Δp = 0 between frequencies. The angles get white sensor noise; Δp is written with 6 decimals and
the angles with 5 (a logger's fixed-point format), with no ``#`` timing lines unless asked.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy import signal
from scipy.linalg import expm

FloatArray = npt.NDArray[np.float64]
M_KG, R0_M = 0.2, 0.3479  # the default arm description
J = M_KG * R0_M**2 / 4.0
HEADER = "time_s,pbar_bar,freq_hz,dp_alpha_bar,dp_beta_bar,alpha_deg,beta_deg"


@dataclass(frozen=True)
class Truth:
    """Per-axis parameters as functions of p̄ (k and η linear in p̄, T and d constant)."""

    k0: float = 8.9
    k1: float = 4.4
    gain: float = 0.85  # η / k [rad/bar]
    T: float = 0.03
    zeta: float = 0.2
    beta_scale: float = 1.1  # β's η relative to α's
    k2: float = 0.0  # curvature of k(p̄) [N·m/rad/bar²]

    def params(self, axis: str, pbar: float) -> tuple[float, float, float, float]:
        """(η, T, d, k) of ``axis`` at ``pbar``."""
        x = pbar - 1.0
        k = self.k0 + self.k1 * x + self.k2 * x * x
        eta = self.gain * k * (self.beta_scale if axis == "beta" else 1.0)
        d = 2.0 * self.zeta * math.sqrt(k * J)
        return eta, self.T, d, k

    def frf(self, axis: str, pbar: float, freq_hz: npt.ArrayLike) -> npt.NDArray[np.complex128]:
        """G(i 2π f) [rad/bar]."""
        eta, tt, d, k = self.params(axis, pbar)
        s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
        return np.asarray(eta / ((tt * s + 1.0) * (J * s * s + d * s + k)))


def _ss(eta: float, tt: float, d: float, k: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    num = [eta]
    den = np.polymul([tt, 1.0], [J, d, k])
    a, b, c, _ = signal.tf2ss(num, den)
    return np.asarray(a), np.asarray(b)[:, 0], np.asarray(c)[0]


def response(
    params: tuple[float, float, float, float],
    amp: float,
    freq_hz: float,
    t: FloatArray,
    hold_hz: float | None,
) -> tuple[FloatArray, FloatArray]:
    """Applied input and exact output at the sample times ``t`` (from rest at ``t = 0``)."""
    a, b, c = _ss(*params)
    w = 2 * np.pi * freq_hz
    if hold_hz is None:
        u = amp * np.sin(w * t)
        # u = Im(amp e^{iωt}): steady state x_ss = Im(X e^{iωt}), X = (iωI - A)^{-1} B amp
        xph = np.linalg.solve(1j * w * np.eye(a.shape[0]) - a, b * amp)
        x_ss = np.imag(np.outer(np.exp(1j * w * t), xph))
        x0 = -x_ss[0]
        h = float(t[1] - t[0])
        phi = expm(a * h)
        free = np.empty_like(x_ss)
        free[0] = x0
        for n in range(1, t.size):
            free[n] = phi @ free[n - 1]
        return u, (x_ss + free) @ c
    held = amp * np.sin(w * np.floor(t * hold_hz + 1e-9) / hold_hz)
    _, y, _ = signal.lsim((a, b[:, None], c[None, :], np.zeros((1, 1))), held, t, interp=False)
    return held, np.asarray(y)


@dataclass
class Recording:
    """Design of one recording; :meth:`write` produces the CSV."""

    fs_hz: float
    hold_hz: float | None
    levels_bar: Sequence[float] = (1.0, 1.05, 1.1, 1.15, 1.2)
    freqs_hz: Sequence[float] = tuple(np.geomspace(0.3, 10.0, 12))
    n_periods: int = 10
    target_deg: float = 4.0
    noise_deg: float = 0.02
    truth: Truth = field(default_factory=Truth)
    seed: int = 0
    meta: dict[str, str] = field(default_factory=dict)
    extra: Callable[[str, float, FloatArray, FloatArray], FloatArray] | None = None

    def rows(self) -> list[FloatArray]:
        """Sample blocks ``[t, p̄, f, Δp_α, Δp_β, α°, β°]`` (one per segment, 1 s pauses)."""
        rng = np.random.default_rng(self.seed)
        t0, out = 0.0, []
        for pb in self.levels_bar:
            for axis in ("alpha", "beta"):
                for f in (round(float(f), 6) for f in self.freqs_hz):
                    p = self.truth.params(axis, pb)
                    amp = math.radians(self.target_deg) / abs(self.truth.frf(axis, pb, f))
                    amp = float(min(max(amp, 0.02), 0.4))
                    n = round(self.n_periods / f * self.fs_hz)
                    t = np.arange(n) / self.fs_hz
                    u, y = response(p, amp, f, t, self.hold_hz)
                    if self.extra is not None:
                        y = self.extra(axis, f, t, y)
                    ang = np.degrees(y) + self.noise_deg * rng.standard_normal(n)
                    other = self.noise_deg * rng.standard_normal(n)
                    dpa, dpb = (u, np.zeros(n)) if axis == "alpha" else (np.zeros(n), u)
                    al, be = (ang, other) if axis == "alpha" else (other, ang)
                    out.append(np.column_stack([t0 + t, np.full(n, pb), np.full(n, f), dpa,
                                                dpb, al, be]))  # fmt: skip
                    t0 += n / self.fs_hz + 1.0
        return out

    def write(self, path: Path) -> Path:
        """Write the CSV (``# key=value`` lines only for ``meta``) and return ``path``."""
        with open(path, "w", encoding="utf-8") as fh:
            for k, v in self.meta.items():
                fh.write(f"# {k}={v}\n")
            fh.write(HEADER + "\n")
            for block in self.rows():
                for r in block:
                    fh.write(f"{r[0]:.6f},{r[1]:.4f},{r[2]:.6f},{r[3]:.6f},{r[4]:.6f},"
                             f"{r[5]:.5f},{r[6]:.5f}\n")  # fmt: skip
        return path
