r"""Frequency-response estimation from one sinusoidal segment.

Two estimators share one result type, :class:`FrequencyPoint`.

``correlate`` — sinusoidal correlation (Ljung, *System Identification*, §6.2) in ratio form on
uniformly sampled data whose period is an integer number ``N_p = f_s / f`` of samples. Per period
``p`` (samples ``k`` of that period, time ``t_k = k / f_s`` counted from the segment start)

.. math::

    \hat G_p = \frac{\sum_k y_k e^{-i\omega t_k}}{\sum_k u_k e^{-i\omega t_k}},
    \qquad \hat G = \frac1P \sum_p \hat G_p,
    \qquad \widehat{\operatorname{var}}\,\hat G = \frac{\sum_p |\hat G_p - \hat G|^2}{P (P-1)}.

Over whole periods the double-frequency terms vanish exactly, a constant offset does not enter, and
harmonics of :math:`\omega` are orthogonal to the fundamental. ``u`` must be the *applied* input.
With white output noise of standard deviation σ and input amplitude α over ``N = P N_p`` samples,
:math:`E|\hat G - G|^2 = 4\sigma^2 / (\alpha^2 N)`.

``sine_fit`` — least squares on the actual time stamps, per period of the excitation, regressing
``u`` and ``y`` on :math:`\cos\omega t, \sin\omega t, 1`. For a fit
:math:`y \approx a_c\cos\omega t + a_s\sin\omega t + c` the phasor is :math:`Y = a_c - i a_s`
(same convention as the correlation), and :math:`\hat G_p = Y_p / U_p`. Use it when the period is
not an integer number of samples or the sampling is not uniform.

Sign convention: :math:`G = |G| e^{i\varphi}` with ``y(t) = |G| α sin(ωt + φ)`` for
``u(t) = α sin(ωt)``; a delay gives a negative phase.

Zero-order-hold correction (``zoh_rate_hz``): when the samples ``u_k`` are held by a ZOH at rate
:math:`f_h = 1/T_h` before reaching a continuous plant, the fundamental of the held signal is
:math:`U\,H_{zoh}(\omega)` with
:math:`H_{zoh} = e^{-i\omega T_h/2}\,\operatorname{sinc}(\omega T_h/2)`,
:math:`\operatorname{sinc}x = \sin x / x`. The option divides :math:`\hat G` by :math:`H_{zoh}` so
that the estimate refers to the continuous plant (up to aliasing of the hold's images, which is
small for a low-pass plant far below :math:`f_h/2`). A known transport delay τ (``delay_s``) is
removed by multiplying by :math:`e^{i\omega\tau}`. Both are off by default: without them the
estimate is the sampled-data response from the recorded ``u`` to the recorded ``y``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

DRIFT_RTOL = 5e-3
"""Default relative first-half/second-half disagreement above which the drift flag may fire."""
DRIFT_Z = 3.0
"""Default multiple of the noise standard deviation of the half difference the drift must exceed."""


@dataclass(frozen=True)
class Diagnostics:
    r"""Quality indicators of one frequency point.

    Attributes
    ----------
    drift_rel : float
        :math:`|\hat G_{first} - \hat G_{second}| / |\hat G|`, first against second half of the
        used periods (odd middle period skipped); a transient still decaying shows here.
    drift_flag : bool
        ``drift_rel > rtol`` and the half difference exceeds ``z`` times its noise standard
        deviation. The noise is estimated from the first differences of the output residual (after
        removing offset and harmonics), :math:`\hat\sigma^2 = \overline{(\Delta^2 r)^2}/6`, which a
        smooth decaying transient barely affects; this assumes white measurement noise (coloured
        low-frequency noise is under-estimated and may raise the flag).
    harmonic_2, harmonic_3 : float
        :math:`|Y(2\omega)| / |Y(\omega)|` and :math:`|Y(3\omega)| / |Y(\omega)|` of the output:
        the stepped-sine analogue of coherence (NaN when above the Nyquist frequency).
    snr_db : float
        Output power of the fundamental over the power of the residual after removing the offset and
        the first three harmonics [dB] (``inf`` for a noise-free steady state).
    dc_offset_out, dc_offset_in : float
        Mean output and mean input over the used window (units of ``y`` and ``u``).
    """

    drift_rel: float
    drift_flag: bool
    harmonic_2: float
    harmonic_3: float
    snr_db: float
    dc_offset_out: float
    dc_offset_in: float


@dataclass(frozen=True)
class FrequencyPoint:
    r"""One estimated point of the frequency response.

    Attributes
    ----------
    freq_hz : float
        Excitation frequency [Hz].
    G : complex
        Estimate :math:`\hat G(i\omega)` [units of y per unit of u].
    var : float
        Complex variance of the estimate :math:`E|\hat G - G|^2` (sum of real and imaginary part
        variances), from the spread of the per-period estimates.
    n_periods : int
        Number of periods averaged.
    diagnostics : Diagnostics
        Quality indicators.
    n_discarded : int
        Number of leading periods discarded as settling.
    """

    freq_hz: float
    G: complex
    var: float
    n_periods: int
    diagnostics: Diagnostics
    n_discarded: int = 0

    @property
    def std(self) -> float:
        r"""Standard deviation :math:`\sqrt{E|\hat G - G|^2}`."""
        return math.sqrt(self.var)


def zoh_factor(freq_hz: npt.ArrayLike, hold_rate_hz: float) -> ComplexArray:
    r"""ZOH frequency factor :math:`e^{-i\omega T_h/2}\operatorname{sinc}(\omega T_h/2)`."""
    w = 2 * np.pi * np.asarray(freq_hz, dtype=float)
    x = w / (2.0 * hold_rate_hz)
    return np.asarray(np.exp(-1j * x) * np.sinc(x / np.pi), dtype=np.complex128)


def samples_per_period(fs_hz: float, freq_hz: float, rtol: float = 1e-9) -> int | None:
    """``N_p = f_s / f`` if it is an integer within ``rtol`` (and ≥ 2), else ``None``."""
    ratio = fs_hz / freq_hz
    n = round(ratio)
    if n >= 2 and abs(ratio - n) <= rtol * ratio:
        return int(n)
    return None


def correlate(
    u: npt.ArrayLike,
    y: npt.ArrayLike,
    fs_hz: float,
    freq_hz: float,
    *,
    n_discard_periods: int = 0,
    zoh_rate_hz: float | None = None,
    delay_s: float = 0.0,
    drift_rtol: float = DRIFT_RTOL,
    drift_z: float = DRIFT_Z,
) -> FrequencyPoint:
    """Sinusoidal-correlation estimate on whole periods of uniformly sampled data.

    Parameters
    ----------
    u, y : array_like
        Applied input and measured output, sampled at ``fs_hz`` from the start of the segment.
    fs_hz : float
        Sample rate [Hz]; ``fs_hz / freq_hz`` must be an integer ≥ 2 (else use :func:`sine_fit`).
    freq_hz : float
        Excitation frequency [Hz].
    n_discard_periods : int
        Leading periods discarded (settling). At least two periods must remain.
    zoh_rate_hz : float, optional
        Rate of the zero-order hold through which ``u`` was applied; divides by the ZOH factor.
    delay_s : float
        Known transport delay [s] to remove.
    drift_rtol, drift_z : float
        Thresholds of the drift flag (see :class:`Diagnostics`).

    Returns
    -------
    FrequencyPoint
    """
    uu = np.asarray(u, dtype=float).ravel()
    yy = np.asarray(y, dtype=float).ravel()
    if uu.shape != yy.shape:
        raise ValueError(f"u and y must have the same length, got {uu.size} and {yy.size}")
    n_p = samples_per_period(fs_hz, freq_hz)
    if n_p is None:
        raise ValueError(
            f"fs_hz / freq_hz = {fs_hz / freq_hz!r} is not an integer >= 2; snap the frequency "
            "or use sine_fit"
        )
    n_total = uu.size // n_p
    n_used = n_total - n_discard_periods
    if n_discard_periods < 0 or n_used < 2:
        raise ValueError(
            f"need at least 2 whole periods after discarding {n_discard_periods}, "
            f"data has {n_total} periods of {n_p} samples"
        )
    start = n_discard_periods * n_p
    stop = start + n_used * n_p
    k = np.arange(start, stop)
    w = 2 * np.pi * freq_hz
    t = k / fs_hz
    uw, yw = uu[start:stop], yy[start:stop]
    e1 = np.exp(-1j * w * t)
    u_p = (uw * e1).reshape(n_used, n_p).sum(axis=1)
    y_p = (yw * e1).reshape(n_used, n_p).sum(axis=1)
    _check_excited(u_p, uw, freq_hz)
    g_p = y_p / u_p
    harmonics = [np.sum(yw * np.exp(-1j * h * w * t)) if n_p > 2 * h else np.nan for h in (2, 3)]
    y_fund = np.sum(yw * e1)
    model = np.full_like(yw, yw.mean())
    for h, yh in zip((1, 2, 3), (y_fund, *harmonics), strict=True):
        if np.isfinite(yh):
            model += 2.0 * np.real(yh / yw.size * np.exp(1j * h * w * t))
    residual = yw - model
    # White-noise variance of one per-period estimate: var(sum n e^{-iwt}) = N_p sigma^2.
    var_gp_noise = n_p * _noise_var(residual) / float(np.mean(np.abs(u_p) ** 2))
    return _finish(
        freq_hz,
        g_p,
        var_gp_noise,
        y_fund,
        harmonics,
        residual,
        yw.size,
        float(yw.mean()),
        float(uw.mean()),
        n_discard_periods,
        zoh_rate_hz,
        delay_s,
        drift_rtol,
        drift_z,
    )


def sine_fit(
    t: npt.ArrayLike,
    u: npt.ArrayLike,
    y: npt.ArrayLike,
    freq_hz: float,
    *,
    n_discard_periods: int = 0,
    zoh_rate_hz: float | None = None,
    delay_s: float = 0.0,
    min_samples_per_period: int = 4,
    drift_rtol: float = DRIFT_RTOL,
    drift_z: float = DRIFT_Z,
) -> FrequencyPoint:
    r"""Least-squares sine-fit estimate on the actual (possibly non-uniform) time stamps.

    Periods are the half-open intervals ``[t_0 + p T, t_0 + (p+1) T)`` with ``t_0 = t[0]`` and
    ``T = 1 / freq_hz``; only periods fully inside the record are used, the record ending one median
    sample interval after the last time stamp (the last sample stands for that interval). In each
    used period ``u`` and ``y`` are regressed on ``cos ωt, sin ωt, 1`` and
    :math:`\hat G_p = Y_p / U_p`.

    Parameters
    ----------
    t : array_like
        Strictly increasing time stamps [s].
    u, y : array_like
        Applied input and measured output at ``t``.
    freq_hz : float
        Excitation frequency [Hz].
    n_discard_periods : int
        Leading periods discarded (settling). At least two periods must remain.
    zoh_rate_hz, delay_s, drift_rtol, drift_z
        As in :func:`correlate`.
    min_samples_per_period : int
        Minimum samples in a used period (≥ 4: three regressors plus one); periods with fewer
        (e.g. after dropped samples) are skipped.

    Returns
    -------
    FrequencyPoint
    """
    tt = np.asarray(t, dtype=float).ravel()
    uu = np.asarray(u, dtype=float).ravel()
    yy = np.asarray(y, dtype=float).ravel()
    if not (tt.shape == uu.shape == yy.shape):
        raise ValueError(f"t, u, y must have equal lengths, got {tt.size}, {uu.size}, {yy.size}")
    if tt.size < 2 or np.any(np.diff(tt) <= 0):
        raise ValueError("t must be strictly increasing with at least two samples")
    period = 1.0 / freq_hz
    span = tt[-1] - tt[0] + float(np.median(np.diff(tt)))
    n_total = math.floor(span / period * (1 + 1e-9) + 1e-9)
    n_used = n_total - n_discard_periods
    if n_discard_periods < 0 or n_used < 2:
        raise ValueError(
            f"need at least 2 whole periods after discarding {n_discard_periods}, "
            f"record spans {n_total} periods"
        )
    w = 2 * np.pi * freq_hz
    phase_idx = np.floor((tt - tt[0]) / period + 1e-9).astype(int)
    sel = (phase_idx >= n_discard_periods) & (phase_idx < n_total)
    tw, uw, yw, pw = tt[sel], uu[sel], yy[sel], phase_idx[sel]
    g_list = []
    u_amp2 = []
    counts = []
    for p in range(n_discard_periods, n_total):
        m = pw == p
        if np.count_nonzero(m) < max(min_samples_per_period, 4):
            # a period thinned by dropped samples is skipped; at least two must remain
            continue
        basis = _basis(tw[m] - tt[0], w, 1)
        coef_u = np.linalg.lstsq(basis, uw[m], rcond=None)[0]
        coef_y = np.linalg.lstsq(basis, yw[m], rcond=None)[0]
        u_phasor = complex(coef_u[1] - 1j * coef_u[2])
        g_list.append(complex(coef_y[1] - 1j * coef_y[2]) / u_phasor)
        u_amp2.append(abs(u_phasor) ** 2)
        counts.append(np.count_nonzero(m))
    if len(g_list) < 2:
        raise ValueError(
            f"fewer than 2 periods with at least {max(min_samples_per_period, 4)} samples remain"
        )
    g_p = np.array(g_list)
    # Whole-window regression with harmonics for the diagnostics; harmonics only below Nyquist.
    mean_rate = (tw.size - 1) / (tw[-1] - tw[0])
    n_h = 3 if mean_rate > 6.5 * freq_hz else 1
    basis = _basis(tw - tt[0], w, n_h)
    coef_y = np.linalg.lstsq(basis, yw, rcond=None)[0]
    coef_u = np.linalg.lstsq(basis[:, :3], uw, rcond=None)[0]
    u_fund = complex(coef_u[1] - 1j * coef_u[2])
    _check_excited(np.array([u_fund]), uw, freq_hz)
    # Phasors scaled like the correlation sums (N/2 · amplitude) for a common _finish.
    scale = yw.size / 2.0
    y_fund = complex(coef_y[1] - 1j * coef_y[2]) * scale
    harmonics = [
        complex(coef_y[2 * h - 1] - 1j * coef_y[2 * h]) * scale if h <= n_h else complex(np.nan)
        for h in (2, 3)
    ]
    residual = yw - basis @ coef_y
    # LS phasor from m samples: E|dY|^2 = 4 sigma^2 / m.
    var_gp_noise = 4.0 * _noise_var(residual) / float(np.mean(counts) * np.mean(u_amp2))
    return _finish(
        freq_hz,
        g_p,
        var_gp_noise,
        y_fund,
        harmonics,
        residual,
        yw.size,
        float(coef_y[0]),
        float(coef_u[0]),
        n_discard_periods,
        zoh_rate_hz,
        delay_s,
        drift_rtol,
        drift_z,
    )


def _basis(t: FloatArray, w: float, n_harmonics: int) -> FloatArray:
    cols = [np.ones_like(t)]
    for h in range(1, n_harmonics + 1):
        cols += [np.cos(h * w * t), np.sin(h * w * t)]
    return np.column_stack(cols)


def _check_excited(u_p: ComplexArray, uw: FloatArray, freq_hz: float) -> None:
    scale = max(float(np.max(np.abs(uw))), 1e-300) * uw.size
    if np.min(np.abs(u_p)) <= 1e-9 * scale / max(u_p.size, 1):
        raise ValueError(f"the input has no component at {freq_hz} Hz in some period")


def _noise_var(residual: FloatArray) -> float:
    # White noise: var(second difference) = 6 sigma^2; a smooth transient at w_d is attenuated by
    # (w_d T_s)^4 and barely counts.
    return float(np.mean(np.diff(residual, 2) ** 2) / 6.0) if residual.size > 2 else 0.0


def _finish(
    freq_hz: float,
    g_p: ComplexArray,
    var_gp_noise: float,
    y_fund: complex,
    harmonics: Sequence[complex],
    residual: FloatArray,
    n_samples: int,
    dc_out: float,
    dc_in: float,
    n_discard: int,
    zoh_rate_hz: float | None,
    delay_s: float,
    drift_rtol: float,
    drift_z: float,
) -> FrequencyPoint:
    n = g_p.size
    g = complex(np.mean(g_p))
    var_p = float(np.sum(np.abs(g_p - g) ** 2) / (n - 1))
    var = var_p / n
    half = n // 2
    g1, g2 = np.mean(g_p[:half]), np.mean(g_p[n - half :])
    drift = float(abs(g1 - g2))
    sd_diff = math.sqrt(2.0 * var_gp_noise / half)
    drift_rel = drift / abs(g) if g != 0 else math.inf
    flag = bool(drift_rel > drift_rtol and drift > drift_z * sd_diff)
    amp_fund = abs(y_fund)
    hd = [abs(h) / amp_fund if amp_fund > 0 and np.isfinite(h) else math.nan for h in harmonics]
    p_fund = 2.0 * (amp_fund / n_samples) ** 2
    p_res = float(np.mean(residual**2))
    # Residual at round-off level counts as noise-free.
    floor = 1e-24 * max(p_fund, 1e-300)
    snr = math.inf if p_res <= floor else 10.0 * math.log10(p_fund / p_res)
    factor = complex(np.exp(1j * 2 * np.pi * freq_hz * delay_s))
    if zoh_rate_hz is not None:
        if not zoh_rate_hz > 0:
            raise ValueError(f"zoh_rate_hz must be > 0, got {zoh_rate_hz!r}")
        factor /= complex(zoh_factor(freq_hz, zoh_rate_hz))
    diag = Diagnostics(drift_rel, flag, hd[0], hd[1], snr, dc_out, dc_in)
    return FrequencyPoint(
        freq_hz=float(freq_hz),
        G=g * factor,
        var=var * abs(factor) ** 2,
        n_periods=n,
        diagnostics=diag,
        n_discarded=n_discard,
    )
