"""An example backend: a complete, self-contained arm that softarm can identify, control and teach.

Use it as the template of your own hardware adapter::

    softarm track --backend examples/linear_arm_backend.py:LinearArm --out runs/example

The arm is simulated here (so the example runs anywhere): each axis is the paper's structure
η/((T s + 1)(J s² + d s + k)) driven by the decoupled pressure difference, integrated exactly
over each 50 Hz period (no gravity: the arm lies flat), and the angles reach the stack
``latency_steps`` outer steps late, like a motion-capture system. On hardware ``step`` would
instead send the three setpoints to the valve board (which runs the 1 kHz pressure loops) and
return its newest state and capture frame.
The contract is in ``docs/backends.md``.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from scipy.linalg import expm

from softarm.allocation import xi_inverse
from softarm.backends.base import Command, Measurement
from softarm.timing import Clock


class LinearArm:
    """A linear two-axis arm behind the backend contract (``clock``, ``reset``, ``step``,
    ``close``).

    Parameters
    ----------
    config : softarm config
        The stack's configuration: rates (``timing``), link mass and radius (``arm``).
    seed : int
        Seed of the measurement noise.
    k : float
        Joint stiffness [N m/rad]; ``eta`` the actuation gain [N m/bar], ``d`` the damping
        [N m s/rad], ``T`` the torque lag [s] (both axes alike).
    noise_deg : float
        Standard deviation of the angle noise [deg].
    latency_steps : int
        Age of the newest angle sample in outer steps (0: none).
    """

    def __init__(
        self, config: Any, seed: int = 0, k: float = 9.4, eta: float = 8.0, d: float = 0.135,
        T: float = 0.003, noise_deg: float = 0.01, latency_steps: int = 0,
    ) -> None:  # fmt: skip
        self.clock = Clock(config.timing.inner_rate_hz, config.timing.outer_rate_hz)
        j = config.arm.link_mass_kg / 4 * config.arm.radius_m**2  # J = M/4 R0², no load mounted
        a = np.array([[0.0, 1.0, 0.0], [-k / j, -d / j, 1.0 / j], [0.0, 0.0, -1.0 / T]])
        b = np.array([0.0, 0.0, eta / T])
        m = np.zeros((4, 4))
        m[:3, :3], m[:3, 3] = a, b
        e = expm(m * self.clock.outer_dt)  # exact zero-order hold over one outer period
        self._ad, self._bd = e[:3, :3], e[:3, 3]
        self._eta, self._k = eta, k
        self._rng = np.random.default_rng(seed)
        self._noise = np.radians(noise_deg)
        self._latency = latency_steps
        self._x = np.zeros((2, 3))
        self._p = np.zeros(3)
        self._tick = 0
        self._frames: deque[tuple[int, float, float]] = deque()

    def _measure(self) -> Measurement:
        self._frames.append((self._tick, *self._x[:, 0]))
        while len(self._frames) > self._latency + 1:
            self._frames.popleft()
        tick, alpha, beta = self._frames[0]
        noise = self._rng.normal(0.0, self._noise, 2)
        return Measurement(
            tick=self._tick, time_s=self.clock.tick_time(self._tick),
            frame=tick // self.clock.ratio, capture_time_s=self.clock.tick_time(tick),
            alpha_rad=float(alpha + noise[0]), beta_rad=float(beta + noise[1]), valid=True,
            p_bar=self._p.copy(),
        )  # fmt: skip

    def reset(self, setpoints_bar: np.ndarray, settle_s: float = 2.0) -> Measurement:
        """Rest at the static equilibrium of ``setpoints_bar`` [bar]; the clock restarts."""
        self._p = np.asarray(setpoints_bar, dtype=float).reshape(3)
        _, dpa, dpb = xi_inverse(*self._p)
        for i, dp in enumerate((float(dpa), float(dpb))):
            self._x[i] = (self._eta * dp / self._k, 0.0, self._eta * dp)  # θ = τ/k, τ = η Δp
        self._tick = 0
        self._frames.clear()
        return self._measure()

    def step(self, command: Command) -> Measurement:
        """Hold the three setpoints [bar] for one outer period and measure."""
        self._p = np.asarray(command.p_sp_bar, dtype=float).reshape(3)
        _, dpa, dpb = xi_inverse(*self._p)
        for i, dp in enumerate((float(dpa), float(dpb))):
            self._x[i] = self._ad @ self._x[i] + self._bd * dp
        self._tick += self.clock.ratio
        return self._measure()

    def close(self) -> None:
        """Nothing to vent in a simulation (hardware: vent all bellows here)."""
