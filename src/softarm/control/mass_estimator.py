r"""Online estimate of the carried load mass m from measurements only (50 Hz).

Model
-----
Per axis i (paper Sec. IV, identified :math:`\eta_i, d_i, k_i` at the applied p̄), with the
inertia :math:`J = (m + M/4) R_0^2` and gravity on β only,
:math:`\tau_g = -(M/2 + m)\,g R_0 \cos\beta`:

.. math::

    J \ddot\theta_i + d_i \dot\theta_i + k_i \theta_i = \eta_i \Delta p_i + \tau_{g,i}.

:math:`\Delta p_i` is the *measured* Delta-Representation pressure (:func:`xi_inverse` of the
three measured bellows pressures, with the stated placement ``arm.bellows_angles_deg``: the
estimator's ``geometry``), i.e. the command after the pressure loop's lag T. The
unknown m enters linearly:

.. math::

    z_i = \eta_i \Delta p_i - d_i \dot\theta_i - k_i \theta_i - \tfrac{M}{4} R_0^2 \ddot\theta_i
          - [i = \beta]\,\tfrac{M}{2} g R_0 \cos\beta = m\,\varphi_i, \qquad
    \varphi_\alpha = R_0^2 \ddot\alpha, \quad \varphi_\beta = R_0^2 \ddot\beta + g R_0 \cos\beta.

Filtered regressor
------------------
Nothing is differentiated: every signal (θ, η Δp, k θ, cos β) passes through the same stable
filter :math:`F(s) = \lambda^2/(s + \lambda)^2` (:class:`RegressorFilter`, exact for the
samples joined by straight lines at the 50 Hz period), whose states give :math:`F\theta`,
:math:`sF\theta` and
:math:`s^2 F\theta = \lambda^2 (\theta - F\theta) - 2\lambda\, sF\theta` exactly. As F is linear
and time invariant, :math:`F z = m\, F\varphi` holds for the filtered signals (p̄-dependent
coefficients are taken inside F: :math:`F[\eta\Delta p]`, :math:`F[k\theta]`; d multiplies
:math:`sF\theta`, exact for a constant d).

Estimator
---------
A scalar Kalman filter on the random walk :math:`m_{n+1} = m_n + w_n`,
:math:`w \sim N(0, q^2 dt)`, with the two filtered equations as measurements. Each has the noise
variance :math:`r_i = n_c\,(\sigma_\tau^2 + \epsilon^2 (F[k\theta]^2 + (d\, sF\theta)^2 +
F[\eta\Delta p]^2))` [N²m²]: a torque floor σ_τ plus a relative error ε of every modelled term
(the identified model is not exact), inflated by the :math:`n_c = \max(1, 2/(\lambda\, dt))`
samples over which the filtered residual is correlated. Update (per axis i):

.. math::

    S = \varphi_i^2 P + r_i, \quad K = P\varphi_i / S, \quad
    \hat m \leftarrow \hat m + K (z_i - \varphi_i \hat m), \quad P \leftarrow (1 - K\varphi_i) P.

Persistence-of-excitation gate: axis i updates only while the mean information
:math:`\overline{\varphi_i^2 / r_i}` over the last ``gate_window_s`` is at least
``excitation_min`` [1/kg²]. On β the gravity term :math:`g R_0\cos\beta` excites m even at rest
(the static load balance); on α only an acceleration does. Without excitation P grows by
:math:`q^2 dt` per step, capped at the prior variance.

Transition window: the seal is measured from the cup pressure (``seal_on_bar``), which passes
it up to a sample before the load lifts off the tray, so on the ``holdoff_s`` samples from the
seal the load indicator s is only known to lie in [0, 1]. There it enters the regressor as its
mean 1/2 (channels w cos β, w (θ − θ_seal) with w the window), and its variance 1/12 as an
error in the variables: :math:`r_i \mathrel{+}= m_{hi}^2 (F[w\varphi_i])^2/12`
(:math:`m_{hi}` the prior's top), so the filtered equations that still remember the window
count less.

Gain tare
---------
The actuation gain drifts from trial to trial (on the twin 2 %, one factor e for the three
bellows: the torque is e η Δp). A trial's z then carries :math:`(1 - e)\,\eta\Delta p` on each
axis, on β the link's weight as well as the load's, so the error of m̂ is
:math:`(1 - e)\,\eta_\beta\Delta p_\beta / (c\,g R_0\cos\beta)`: about 3 (1 − e) m at
0.125 kg. The α axis holds the pick pose (α = −30°) against a static torque of ≈ 7 N·m and
carries no gravity, so its balance measures the trial's gain: with b_α(p̄) and s_α(p̄), the α
balance without load and its change per kg of load (calibration holds, their mean gain),

.. math::

    1 - \hat e = \frac{\sum (z_\alpha - b_\alpha) - \hat m \sum (s_\alpha F[s] +
    \varphi_\alpha)}{\sum F[\eta_\alpha\Delta p_\alpha]}

over the updates since the seal (at the current m̂; F[s] the filtered load indicator, 1/2 on the
transition window), and z_β loses :math:`(1 - \hat e)\,F[\eta_\beta\Delta p_\beta]` before each
update. On a static balance with η Δp_meas = τ/e it is exact up to the transition window
(``tests/control/test_mass_gain_tare.py``).
The tare is only as good as its denominator: with N updates of noise σ_τ
(``torque_noise_nm``, correlated over ``n_corr`` samples by the filter) its standard error is
:math:`\sigma_e = \sqrt{N n_{corr}}\,\sigma_\tau / |\sum F[\eta_\alpha\Delta p_\alpha]|`.
A pick pose whose α balance is near zero (α where k α + B_α ≈ 0) makes it blow up, so the tare
is applied only while σ_e ≤ ``tare_stderr_max`` (the calibration's own target, its gain's
relative standard error ``calibration_stderr_rel``: a tare known less well than the gain it
corrects is not used); otherwise 1 − ê = 0. At the default pick (≈ 7 N·m) σ_e is ≈ 0.2 % after
one update.
On only when the calibration carries the α balance (``alpha_biases_nm``,
``alpha_slopes_nm_kg``) and ``pick_and_place.mass_estimation.gain_tare``; docs/mass_estimation.md.

Grip events (detected by the stack from the cup pressure) reset it: the seal sets
:math:`\hat m` to the prior's centre with the variance of a uniform prior,
:math:`P = (m_{hi} - m_{lo})^2/12`, and no update for ``holdoff_s`` (the filter still remembers
the samples before the object hung on the cup); the release sets :math:`\hat m = 0`, P = 0 (no
load, known).

The object lies in the prior range (the user says so), so the estimate reported is the mode of
the posterior of the filter's Gaussian N(m̂, P) under the uniform prior on [m_lo, m_hi]: m̂
clipped to the range (the MAP; the truncated normal's mean would lift an object at the range's
end by 0.8σ), with σ = √P. Inside the range that is m̂; an estimate the data drive outside it
(a light object, whose static load torque, 0.17 N·m at 0.05 kg, is within the model's per-trial
error: estimates of 0.025 kg for a 0.05 kg object were measured) is reported at the range's end
instead of halving the believed mass. The filter's own state is not clipped (the prior is not
counted again at every sample).

The scheduled mass follows :math:`\hat m` through :class:`RateLimiter` (dm/dt ≤ the configured
``rate_limit_kg_s`` up, −dm/dt ≤ ``rate_down_kg_s`` down).
:func:`softarm.control.schedule_rate.certify_schedule` certifies the scheduled loop for every
schedule inside a set S(m) of scheduled loads around the plant's load m, at any rate (a
Lyapunov function by LMI); the limiter's rates are a performance choice, not a stability
condition (docs/mass_estimation.md, "Schedule and its stability").
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from softarm.allocation import BellowsGeometry, xi_inverse
from softarm.control.feedback import LPVModelLike, clip_pbar

Array = NDArray[np.float64]
# filtered channels: θ_α, θ_β, η_α Δp_α, η_β Δp_β, k_α θ_α, k_β θ_β, cos β, the load
# indicator s (1 from the seal on) times cos β, θ_α − θ_α(seal) and θ_β − θ_β(seal), and the
# same three times the transition window w (1 on the hold-off samples, where s is uncertain)
_TH_A, _TH_B, _TP_A, _TP_B, _TK_A, _TK_B, _COS_B, _S_COS_B, _S_TH_A, _S_TH_B = range(10)
_W_COS_B, _W_TH_A, _W_TH_B = range(10, 13)
_S, _W = 13, 14  # the load indicator s and the window w themselves (the tare's load coupling)
N_CHANNELS = 15


@dataclass(frozen=True)
class MassEstimatorConfig:
    """Settings of :class:`MassEstimator` (``pick_and_place.mass_estimation``).

    Attributes
    ----------
    filter_hz : float
        Corner f of F(s) = λ²/(s + λ)², λ = 2πf [Hz]; well below the 25 Hz Nyquist frequency.
    holdoff_s : float
        No update for this long after the seal [s]; its samples are the transition window,
        where the load indicator is taken as 1/2 with variance 1/12 (module docstring).
    torque_noise_nm : float
        σ_τ, floor of the filtered torque residual [N·m].
    model_rel_error : float
        ε, relative error of each modelled torque term.
    process_std_kg : float
        q, random-walk σ of m [kg/√s].
    excitation_min : float
        PE gate threshold on the mean φ²/r over the window [1/kg²].
    gate_window_s : float
        PE gate window [s].
    dt_s : float
        Sample period [s] (the outer period).
    gain, bias_nm : float
        Calibration c, b (:func:`calibration`): φ is scaled by c, b [N·m] is taken off z_β.
    pbar_levels_bar, gains, biases_nm : tuple of float
        Calibration per p̄ level (increasing) [bar]; if given, (c, b) at the applied p̄ is
        their linear interpolation c(p̄), b(p̄) (held at the end values
        outside the levels) and ``gain``/``bias_nm`` are unused.
    alpha_biases_nm, alpha_slopes_nm_kg : tuple of float
        The α balance without load b_α(p̄) [N·m] and its change with the load s_α(p̄)
        [N·m/kg] per level (from the calibration holds); if given (one each per level), the
        per-trial gain tare is on (module docstring, "Gain tare").
    tare_stderr_max : float
        Largest standard error of the gain tare that is applied (module docstring, "Gain
        tare"); ``pick_and_place.mass_estimation.calibration_stderr_rel``.
    """

    filter_hz: float = 4.0
    holdoff_s: float = 0.04
    torque_noise_nm: float = 0.01
    model_rel_error: float = 0.05
    process_std_kg: float = 0.003
    excitation_min: float = 1.0
    gate_window_s: float = 0.2
    dt_s: float = 0.02
    gain: float = 1.0
    bias_nm: float = 0.0
    pbar_levels_bar: tuple[float, ...] = ()
    gains: tuple[float, ...] = ()
    biases_nm: tuple[float, ...] = ()
    alpha_biases_nm: tuple[float, ...] = ()
    alpha_slopes_nm_kg: tuple[float, ...] = ()
    tare_stderr_max: float = 0.005

    def __post_init__(self) -> None:
        lv, n = self.pbar_levels_bar, len(self.pbar_levels_bar)
        na, ns = len(self.alpha_biases_nm), len(self.alpha_slopes_nm_kg)
        if (na or ns) and not (na == ns == max(n, 1)):
            raise ValueError(
                f"alpha_biases_nm and alpha_slopes_nm_kg need one value per p̄ level "
                f"({max(n, 1)}), got {na} and {ns}"
            )
        if not (len(self.gains) == n and len(self.biases_nm) == n):
            raise ValueError(
                f"pbar_levels_bar, gains and biases_nm need one value per level, got {n}, "
                f"{len(self.gains)}, {len(self.biases_nm)}"
            )
        if any(b <= a for a, b in itertools.pairwise(lv)):
            raise ValueError(f"pbar_levels_bar must increase strictly, got {lv!r}")

    def calibration_at(self, pbar_bar: float) -> tuple[float, float]:
        """(c, b) at the applied p̄ [bar]: interpolated between the levels, else (gain, bias)."""
        if not self.pbar_levels_bar:
            return self.gain, self.bias_nm
        lv = self.pbar_levels_bar
        return float(np.interp(pbar_bar, lv, self.gains)), float(
            np.interp(pbar_bar, lv, self.biases_nm)
        )

    def alpha_balance_at(self, pbar_bar: float) -> tuple[float, float] | None:
        """(b_α [N·m], s_α [N·m/kg]) at the applied p̄ (interpolated like
        :meth:`calibration_at`); None: no tare."""
        if not self.alpha_biases_nm:
            return None
        if not self.pbar_levels_bar:
            return float(self.alpha_biases_nm[0]), float(self.alpha_slopes_nm_kg[0])
        lv = self.pbar_levels_bar
        return float(np.interp(pbar_bar, lv, self.alpha_biases_nm)), float(
            np.interp(pbar_bar, lv, self.alpha_slopes_nm_kg)
        )


class RegressorFilter:
    r"""F(s) = λ²/(s + λ)² on a vector of signals, discretised exactly for linear interpolation.

    State per channel (x₁, x₂) = (Fu, sFu): :math:`\dot x_1 = x_2`,
    :math:`\dot x_2 = \lambda^2 (u - x_1) - 2\lambda x_2`, driven by the samples joined by
    straight lines (first-order hold: over :math:`[t_{n-1}, t_n]`,
    :math:`u = u_{n-1} + (u_n - u_{n-1})(t - t_{n-1})/dt`). With
    :math:`E = \exp\begin{pmatrix} A\,dt & B\,dt & 0 \\ 0 & 0 & 1 \\ 0 & 0 & 0
    \end{pmatrix}`: :math:`x_n = E_{11} x_{n-1} + E_{12} u_{n-1} + E_{13} (u_n - u_{n-1})`.
    At sample n, :meth:`step` returns :math:`(x_1, x_2, \lambda^2 (u_n - x_1) - 2\lambda x_2)`:
    exactly F, sF and s²F of the interpolated signal at :math:`t_n`, for every channel alike,
    so the filtered regression is consistent (its only error is the interpolation's,
    :math:`O(dt^2 \ddot u)`).
    """

    def __init__(self, lam_rad_s: float, dt_s: float, n: int) -> None:
        M = np.zeros((4, 4))
        M[:2, :2] = np.array([[0.0, 1.0], [-(lam_rad_s**2), -2.0 * lam_rad_s]]) * dt_s
        M[1, 2] = lam_rad_s**2 * dt_s
        M[2, 3] = 1.0
        E = scipy.linalg.expm(M)
        self.phi, self.g0, self.g1 = E[:2, :2], E[:2, 2], E[:2, 3]
        self.lam = lam_rad_s
        self.x = np.zeros((2, n))
        self.u_prev = np.zeros(n)
        self.started = False

    def step(self, u: Array) -> tuple[Array, Array, Array]:
        """Take sample ``u`` (one value per channel); (Fu, sFu, s²Fu) at this sample."""
        u = np.asarray(u, dtype=float)
        if not self.started:  # start at the steady state of the first sample (no transient)
            self.x[0], self.x[1] = u, 0.0
            self.started = True
        else:
            self.x = (
                self.phi @ self.x
                + np.outer(self.g0, self.u_prev)
                + np.outer(self.g1, u - self.u_prev)
            )
        self.u_prev = u.copy()
        x1, x2 = self.x[0].copy(), self.x[1].copy()
        return x1, x2, self.lam**2 * (u - x1) - 2.0 * self.lam * x2


@dataclass(frozen=True)
class MassEstimate:
    """The estimator's output at one sample: m̂ [kg], σ = √P [kg], which axes updated."""

    mass_kg: float
    sigma_kg: float
    active_alpha: bool
    active_beta: bool


class MassEstimator:
    """Scalar Kalman filter of the load mass on the filtered regressor (module docstring).

    Parameters
    ----------
    model : LPVModelLike
        The identified model (η, d, k at p̄; M, R0, g).
    config : MassEstimatorConfig
        Filter, noise and gate settings.
    prior_kg : (float, float)
        The prior range [lo, hi] of the object's mass [kg], used at each seal.
    geometry : BellowsGeometry, optional
        The bellows placement (``arm.bellows_angles_deg``) through which the measured bellows
        pressures [bar] become (p̄, Δp_α, Δp_β) [bar] (:func:`softarm.allocation.xi_inverse`);
        default the paper's (0°, 120°, 240°).
    """

    def __init__(
        self,
        model: LPVModelLike,
        config: MassEstimatorConfig,
        prior_kg: tuple[float, float],
        geometry: BellowsGeometry | None = None,
    ) -> None:
        self.model, self.cfg, self.prior = model, config, prior_kg
        self.geometry = geometry
        lam = 2.0 * math.pi * config.filter_hz
        self.filter = RegressorFilter(lam, config.dt_s, N_CHANNELS)
        self.n_corr = max(1.0, 2.0 / (lam * config.dt_s))
        self.m, self.P = 0.0, 0.0
        self.loaded = False
        self.holdoff = 0
        n_win = max(1, round(config.gate_window_s / config.dt_s))
        self.info: tuple[deque[float], deque[float]] = (deque(maxlen=n_win), deque(maxlen=n_win))
        self.last_theta: tuple[float, float] | None = None
        self.seal_theta: tuple[float, float] | None = None  # the angles at the seal [rad]
        # Σ (z_α − b_α), Σ (s_α F[s] + φ_α), Σ F[η_α Δp_α] over the samples since the seal
        self.tare_sums = [0.0, 0.0, 0.0]
        self.tare_n = 0  # updates in tare_sums
        self.last_tp = (0.0, 0.0)  # F[η Δp] of the last sample, per axis [N·m]
        self.last_load = 0.0  # F[s] of the last sample (the filtered load indicator)
        self.last_alpha: tuple[float, float] | None = None  # (b_α, s_α) of the last sample

    @property
    def gain_tare(self) -> float:
        """The trial's relative gain error 1 − ê measured so far at the current m̂ (0 without
        data or tare): (Σ (z_α − b_α) − m̂ Σ (s_α F[s] + φ_α)) / Σ F[η_α Δp_α]."""
        num, load, den = self.tare_sums
        if self.tare_n == 0 or self.tare_stderr() > self.cfg.tare_stderr_max:
            return 0.0
        return (num - self.m * load) / den

    def tare_stderr(self) -> float:
        """Standard error σ_e = √(N n_corr) σ_τ / |Σ F[η_α Δp_α]| of :attr:`gain_tare` over the
        N updates since the seal (inf without data)."""
        den = abs(self.tare_sums[2])
        if self.tare_n == 0 or den == 0.0:
            return math.inf
        return math.sqrt(self.tare_n * self.n_corr) * self.cfg.torque_noise_nm / den

    @property
    def prior_mean(self) -> float:
        """Centre of the prior range [kg]."""
        return 0.5 * (self.prior[0] + self.prior[1])

    @property
    def prior_var(self) -> float:
        """Variance of the uniform prior [kg²]: (hi − lo)²/12."""
        return (self.prior[1] - self.prior[0]) ** 2 / 12.0

    def posterior(self) -> tuple[float, float]:
        """(mode, σ) [kg] of the posterior while loaded: m̂ clipped to the prior range, √P
        (module docstring); (m̂, √P) otherwise."""
        sd = math.sqrt(self.P)
        if not self.loaded:
            return self.m, sd
        return min(max(self.m, self.prior[0]), self.prior[1]), sd

    def on_seal(self) -> None:
        """Grip measured: the object hangs on the cup; m̂ ← prior centre, P ← prior variance."""
        self.m, self.P, self.loaded = self.prior_mean, self.prior_var, True
        self.seal_theta = None  # taken at the first sample with the load
        self.holdoff = round(self.cfg.holdoff_s / self.cfg.dt_s)
        self.tare_sums = [0.0, 0.0, 0.0]
        self.tare_n = 0
        for q in self.info:
            q.clear()

    def on_release(self) -> None:
        """Grip measured gone (ejection or loss): no load, known (m̂ = 0, P = 0)."""
        self.m, self.P, self.loaded = 0.0, 0.0, False
        self.seal_theta = None

    def _signals(
        self, theta: tuple[float, float], p_bar: Array, pbar_sched: float
    ) -> tuple[Array, tuple[float, float]]:
        """Raw channels (see the module constants) and (d_α, d_β) at p̄."""
        _, dpa, dpb = xi_inverse(float(p_bar[0]), float(p_bar[1]), float(p_bar[2]), self.geometry)
        pa = self.model.axis_params("alpha", pbar_sched)
        pb = self.model.axis_params("beta", pbar_sched)
        if self.loaded and self.seal_theta is None:
            self.seal_theta = theta
        s0 = self.seal_theta
        w = 1.0 if (s0 is not None and self.holdoff > 0) else 0.0  # the transition window
        u = np.array(
            [
                theta[0],
                theta[1],
                pa.eta * float(dpa),
                pb.eta * float(dpb),
                pa.k * theta[0],
                pb.k * theta[1],
                math.cos(theta[1]),
                0.0 if s0 is None else math.cos(theta[1]),
                0.0 if s0 is None else theta[0] - s0[0],
                0.0 if s0 is None else theta[1] - s0[1],
                w * math.cos(theta[1]),
                0.0 if s0 is None else w * (theta[0] - s0[0]),
                0.0 if s0 is None else w * (theta[1] - s0[1]),
                0.0 if s0 is None else 1.0,
                w,
            ]
        )
        return u, (pa.d, pb.d)

    def regressors(
        self, theta: tuple[float, float], p_bar: Array, pbar_bar: float
    ) -> tuple[Array, Array, Array]:
        """Filter one sample; (z, φ, r) per axis (α, β): z = m φ + noise of variance r."""
        mdl = self.model
        pb = clip_pbar(mdl, pbar_bar)
        u, d = self._signals(theta, p_bar, pb)
        f, fd, fdd = self.filter.step(u)
        R0, g, M = mdl.radius_m, mdl.gravity_m_s2, mdl.link_mass_kg
        c = self.cfg
        gain, bias = c.calibration_at(pb)
        # the load hangs on the arm from the seal on: z = m s φ, filtered F z = m F[s φ]
        phi = gain * np.array([R0**2 * fdd[_S_TH_A], R0**2 * fdd[_S_TH_B] + g * R0 * f[_S_COS_B]])
        # the window's part of it: s is somewhere in [0, 1] there (uniform: mean 1/2, var 1/12)
        dphi = gain * np.array([R0**2 * fdd[_W_TH_A], R0**2 * fdd[_W_TH_B] + g * R0 * f[_W_COS_B]])
        phi = phi - 0.5 * dphi
        z = np.empty(2)
        r = np.empty(2)
        for i, (th, tp, tk) in enumerate(((_TH_A, _TP_A, _TK_A), (_TH_B, _TP_B, _TK_B))):
            damp = d[i] * fd[th]
            z[i] = f[tp] - damp - f[tk] - M / 4.0 * R0**2 * fdd[th]
            terms = f[tk] ** 2 + damp**2 + f[tp] ** 2
            r[i] = self.n_corr * (c.torque_noise_nm**2 + c.model_rel_error**2 * terms)
            r[i] += (self.prior[1] * dphi[i]) ** 2 / 12.0
        z[1] -= M / 2.0 * g * R0 * f[_COS_B] + bias
        self.last_tp = (float(f[_TP_A]), float(f[_TP_B]))
        self.last_load = float(f[_S] - 0.5 * f[_W])  # F[s], s = 1/2 on the window
        self.last_alpha = c.alpha_balance_at(pb)
        return z, phi, r

    def _tare(self, z: Array, phi: Array) -> None:
        r"""Per-trial gain tare of ``z`` (in place): add this sample's α balance to the sums
        of :attr:`gain_tare` and take :math:`(1 - \hat e) F[\eta_\beta\Delta p_\beta]` off
        :math:`z_\beta` (module docstring, "Gain tare")."""
        if self.last_alpha is None:
            return
        b_a, s_a = self.last_alpha
        self.tare_sums[0] += float(z[0]) - b_a
        self.tare_sums[1] += s_a * self.last_load + float(phi[0])
        self.tare_sums[2] += self.last_tp[0]
        self.tare_n += 1
        z[1] -= self.gain_tare * self.last_tp[1]

    def update(
        self, theta: tuple[float, float] | None, p_bar: Array, pbar_bar: float
    ) -> MassEstimate:
        """One 50 Hz sample: measured angles [rad] (None: invalid frame), measured bellows
        pressures [bar], applied p̄ [bar]. Returns the estimate after the sample."""
        valid = theta is not None and all(math.isfinite(v) for v in theta)
        if valid:
            assert theta is not None
            self.last_theta = theta
        th = self.last_theta
        if th is None or not np.all(np.isfinite(p_bar)):
            return MassEstimate(self.m, math.sqrt(self.P), False, False)
        z, phi, r = self.regressors(th, p_bar, pbar_bar)
        active = [False, False]
        if not self.loaded:
            return MassEstimate(self.m, 0.0, False, False)
        self.P = min(self.P + self.cfg.process_std_kg**2 * self.cfg.dt_s, self.prior_var)
        if self.holdoff > 0:
            self.holdoff -= 1
            return MassEstimate(*self.posterior(), False, False)
        if valid:
            self._tare(z, phi)
        for i in range(2):
            self.info[i].append(float(phi[i] ** 2 / r[i]))
            excited = float(np.mean(self.info[i])) >= self.cfg.excitation_min
            if valid and excited:
                s = phi[i] ** 2 * self.P + r[i]
                k = self.P * phi[i] / s
                self.m += k * (z[i] - phi[i] * self.m)
                self.P = max((1.0 - k * phi[i]) * self.P, 0.0)
                active[i] = True
        return MassEstimate(*self.posterior(), active[0], active[1])


def calibration(z0: float, z1: float, phi: float, mass_kg: float) -> tuple[float, float]:
    r"""Gain and bias (c, b) of the β regression from two static holds of one pose: without
    load (mean :math:`z_0`) and with a weighed calibration load ``mass_kg`` (mean
    :math:`z_1`), φ the (uncalibrated) regressor there: :math:`b = z_0`,
    :math:`c = (z_1 - z_0)/(m\,\varphi)`.

    The identified η, d, k are fitted relative to the assumed inertia (M/4) R0², so they carry
    its error as a common scale; c absorbs it (on the default twin c ≈ 0.84, which would
    otherwise bias m̂ by −16 %), b the static torque the model misses at the pose.
    """
    if not (mass_kg > 0 and math.isfinite(phi) and phi != 0):
        raise ValueError("calibration needs a load > 0 and a finite, non-zero regressor")
    if not (math.isfinite(z0) and math.isfinite(z1)):
        raise ValueError("calibration needs finite hold regressions (no valid frames?)")
    return (z1 - z0) / (mass_kg * phi), z0


class RateLimiter:
    """Δm ≤ ``rate_kg_s`` · ``dt_s`` up and −Δm ≤ ``down_kg_s`` · ``dt_s`` down per step toward
    the target (the schedule's slow variation; ``down_kg_s`` defaults to ``rate_kg_s``).

    Coming down slowly keeps the schedule above the load while it settles and does not drop
    the gravity feedforward of a light object at once (which rebounds it toward the tray).
    Stability does not rest on the rates: every schedule inside the certified set is stable
    (:mod:`softarm.control.schedule_rate`).
    ``reset(value)`` jumps (used only at grip events, where the plant itself changes).
    """

    def __init__(
        self, rate_kg_s: float, dt_s: float, value: float = 0.0, down_kg_s: float | None = None
    ) -> None:
        down = rate_kg_s if down_kg_s is None else down_kg_s
        if not (rate_kg_s > 0 and down > 0):
            raise ValueError(f"rate_kg_s and down_kg_s must be > 0, got {rate_kg_s!r}, {down!r}")
        self.step_max = rate_kg_s * dt_s
        self.step_down = down * dt_s
        self.value = value

    def reset(self, value: float) -> None:
        """Set the output to ``value`` at once."""
        self.value = value

    def __call__(self, target: float) -> float:
        """Move toward ``target`` by at most one step; returns the new output."""
        self.value += min(max(target - self.value, -self.step_down), self.step_max)
        return self.value
