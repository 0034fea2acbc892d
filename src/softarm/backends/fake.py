"""A fake backend for fast tests: the paper's linear model per axis, no pneumatics, no noise.

Each axis is G_i(s) = η_i/(T_i s + 1) · 1/(J s² + d_i s + k_i) with J = (m + M/4) R0² (paper
eq. 13), driven by the Δp_i obtained from the commanded setpoints through ξ⁻¹ of the fake arm's
bellows placement (``geometry``; :func:`fake_cell` takes the stated ``arm.bellows_angles_deg``:
the fake has no placement of its own) and held over the outer period (exact ZOH discretisation
at the outer rate). Optional gravity acts on β as the constant-coefficient torque
−(M/2 + m) g R0 (linearised at β = 0). Measurements are exact and arrive without latency. The
fake plant owns its parameters: it stands in for an arm, so tests can check identification and
control against known truth.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from softarm.allocation import BellowsGeometry, xi_inverse
from softarm.backends.base import Command, Measurement
from softarm.model.params import AxisParams, inertia
from softarm.timing import Clock


def _axis_ss(ap: AxisParams, j: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Continuous state space (x = [θ, θ̇, τ]) of one axis with torque lag T."""
    a = np.array(
        [[0.0, 1.0, 0.0], [-ap.k / j, -ap.d / j, 1.0 / j], [0.0, 0.0, -1.0 / ap.T]],
    )
    b = np.array([[0.0], [0.0], [ap.eta / ap.T]])
    return a, b


def _zoh(
    a: NDArray[np.float64], b: NDArray[np.float64], dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n:] = b
    e = expm(m * dt)
    return e[:n, :n], e[:n, n:]


class FakeBackend:
    """Linear decoupled arm at the outer rate (implements the backend protocol).

    Parameters
    ----------
    alpha, beta : AxisParams
        The fake arm's true parameters per axis.
    link_mass_kg, radius_m, load_mass_kg, gravity_m_s2 : float
        Link mass M [kg], radius R0 [m], load at the tip m [kg], gravity on β [m/s²].
    clock : Clock, optional
        Rates (default: 1 kHz inner, 50 Hz outer).
    geometry : BellowsGeometry, optional
        Bellows placement: the setpoints [bar] drive the axes through its ξ⁻¹
        (:func:`softarm.allocation.xi_inverse`, gauge pressures); default the paper's.
    """

    def __init__(
        self,
        alpha: AxisParams,
        beta: AxisParams,
        link_mass_kg: float = 0.2,
        radius_m: float = 0.3479,
        load_mass_kg: float = 0.0,
        gravity_m_s2: float = 0.0,
        clock: Clock | None = None,
        geometry: BellowsGeometry | None = None,
    ) -> None:
        self.clock = clock or Clock()
        self.geometry = geometry
        self.params = {"alpha": alpha, "beta": beta}
        self.gravity_torque = (link_mass_kg / 2 + load_mass_kg) * gravity_m_s2 * radius_m
        j = inertia(load_mass_kg, link_mass_kg, radius_m)
        self._ad: list[NDArray[np.float64]] = []
        self._bd: list[NDArray[np.float64]] = []
        for ap in (alpha, beta):
            a, b = _axis_ss(ap, j)
            ad, bd = _zoh(a, b, self.clock.outer_dt)
            self._ad.append(ad)
            self._bd.append(bd)
        # gravity enters the β acceleration as a constant torque
        a_b, _ = _axis_ss(beta, j)
        g_in = np.array([[0.0], [1.0 / j], [0.0]])
        _, self._bg = _zoh(a_b, g_in, self.clock.outer_dt)
        self.x = [np.zeros(3), np.zeros(3)]
        self.tick = 0
        self.frame = 0
        self._sp = np.zeros(3)

    def _meas(self) -> Measurement:
        return Measurement(
            tick=self.tick,
            time_s=self.clock.tick_time(self.tick),
            frame=self.frame,
            capture_time_s=self.clock.tick_time(self.tick),
            alpha_rad=float(self.x[0][0]),
            beta_rad=float(self.x[1][0]),
            valid=True,
            p_bar=self._sp.copy(),
        )

    def reset(self, setpoints_bar: NDArray[np.float64], settle_s: float = 2.0) -> Measurement:
        """Start at the static equilibrium of the setpoints (the fake settles instantly)."""
        self._sp = np.asarray(setpoints_bar, dtype=float).reshape(3)
        _, dpa, dpb = xi_inverse(self._sp[0], self._sp[1], self._sp[2], self.geometry)
        for i, (ap, dp) in enumerate(zip(self.params.values(), (dpa, dpb), strict=True)):
            tau = ap.eta * float(dp) - (self.gravity_torque if i == 1 else 0.0)
            self.x[i] = np.array([tau / ap.k, 0.0, ap.eta * float(dp)])
        self.tick = 0
        self.frame = 0
        return self._meas()

    def step(self, command: Command) -> Measurement:
        """Hold ``command`` over one outer period (exact ZOH) and measure."""
        self._sp = np.asarray(command.p_sp_bar, dtype=float).reshape(3)
        _, dpa, dpb = xi_inverse(self._sp[0], self._sp[1], self._sp[2], self.geometry)
        for i, dp in enumerate((float(dpa), float(dpb))):
            nxt = self._ad[i] @ self.x[i] + self._bd[i][:, 0] * dp
            if i == 1:
                nxt -= self._bg[:, 0] * self.gravity_torque
            self.x[i] = nxt
        self.tick += self.clock.ratio
        self.frame += 1
        return self._meas()

    def close(self) -> None:
        """Nothing to release."""


class FakeCell:
    """A pipeline cell of :class:`FakeBackend` s (no gripper, so no pick-and-place score).

    Parameters
    ----------
    alpha, beta : AxisParams
        The fake arm's true parameters per axis.
    link_mass_kg, radius_m, gravity_m_s2 : float
        Link mass M [kg], radius R0 [m], gravity on β [m/s²].
    clock : Clock, optional
        Rates (default: 1 kHz inner, 50 Hz outer).
    geometry : BellowsGeometry, optional
        Bellows placement of the fake arm (default the paper's).
    """

    kind = "fake"

    def __init__(
        self,
        alpha: AxisParams,
        beta: AxisParams,
        link_mass_kg: float = 0.2,
        radius_m: float = 0.3479,
        gravity_m_s2: float = 0.0,
        clock: Clock | None = None,
        geometry: BellowsGeometry | None = None,
    ) -> None:
        self.alpha, self.beta = alpha, beta
        self.link_mass_kg, self.radius_m, self.gravity_m_s2 = link_mass_kg, radius_m, gravity_m_s2
        self.clock = clock or Clock()
        self.geometry = geometry

    def backend(self, load_kg: float = 0.0, with_object: bool = False) -> FakeBackend:
        """A fake arm with ``load_kg`` fixed at the tip (``with_object`` is not modelled)."""
        return FakeBackend(
            self.alpha,
            self.beta,
            self.link_mass_kg,
            self.radius_m,
            load_kg,
            self.gravity_m_s2,
            self.clock,
            self.geometry,
        )

    def reset(
        self, backend: Any, setpoints_bar: NDArray[np.float64], settle_s: float, trial: int
    ) -> Measurement:
        """Start at rest (the fake has no slow state and no per-trial disturbance)."""
        return backend.reset(setpoints_bar, settle_s)  # type: ignore[no-any-return]

    def observer(self, backend: Any) -> None:
        """No ground-truth channels beyond the (exact) measurements."""
        return None

    def score(self, backend: Any) -> None:
        """No judge: the fake has no gripper or scene."""
        return None


def fake_cell(cfg: Any, seed: int = 0, **options: float) -> FakeCell:
    """The ``fake`` backend of ``--backend fake``: both axes with the same true parameters.

    Options (all optional): ``eta`` [N m/bar], ``T`` [s], ``d`` [N m s/rad], ``k`` [N m/rad]
    (defaults about the built-in twin's at p̄ = 1.1 bar) and ``gravity_m_s2``; link mass,
    radius and the bellows placement (``arm.bellows_angles_deg``: the fake arm is built as
    stated) come from ``cfg.arm``, the rates from ``cfg.timing``. ``seed`` is unused (the fake
    has no noise).
    """
    known = {"eta", "T", "d", "k", "gravity_m_s2"}
    unknown = set(options) - known
    if unknown:
        raise ValueError(
            f"backend.options: unknown key(s) {sorted(unknown)}; allowed {sorted(known)}"
        )
    p = AxisParams(
        eta=float(options.get("eta", 8.0)),
        T=float(options.get("T", 0.003)),
        d=float(options.get("d", 0.135)),
        k=float(options.get("k", 9.4)),
    )
    clock = Clock(cfg.timing.inner_rate_hz, cfg.timing.outer_rate_hz)
    g = float(options.get("gravity_m_s2", 0.0))
    geo = BellowsGeometry(cfg.arm.bellows_angles_deg)
    return FakeCell(p, p, cfg.arm.link_mass_kg, cfg.arm.radius_m, g, clock, geo)
