"""Stand-in identified model and a small plant simulator for the control tests.

Parameters follow the twin's parameter sheet (docs): η ≈ 10 N·m/bar, T ≈ 20 ms, d ≈ 0.1 N·m·s/rad,
k(p̄) = 10 N·m/rad at 1.0 bar rising linearly by 20 % to 1.2 bar; M = 0.2 kg, R0 = 0.3479 m.
η and T vary a little with p̄ and between axes so that scheduling is exercised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softarm.model.params import Axis, AxisParams, inertia


@dataclass(frozen=True)
class StandInModel:
    link_mass_kg: float = 0.2
    radius_m: float = 0.3479
    gravity_m_s2: float = 9.81
    pbar_range_bar: tuple[float, float] = (1.0, 1.2)

    def axis_params(self, axis: Axis, pbar_bar: float) -> AxisParams:
        dp = pbar_bar - 1.0
        scale = 1.0 if axis == "alpha" else 1.05
        return AxisParams(
            eta=10.0 * scale * (1.0 + 0.1 * dp),
            T=0.02 * (1.0 - 0.5 * dp),
            d=0.1 * (1.0 + 0.5 * dp),
            k=10.0 * scale * (1.0 + dp),
        )

    def inertia(self, mass_kg: float) -> float:
        return inertia(mass_kg, self.link_mass_kg, self.radius_m)


class AxisPlant:
    """One axis of G = η/(Ts+1)·1/(Js²+ds+k), optionally with gravity −G cos θ, input held over dt.

    Integrated with RK4 at ``substeps`` per controller period (exact enough: 1 ms steps against a
    fastest time constant of 16 ms).
    """

    def __init__(
        self,
        params: AxisParams,
        J: float,
        gravity_nm: float = 0.0,
        theta0: float = 0.0,
        dt: float = 0.02,
        substeps: int = 20,
    ) -> None:
        self.p, self.J, self.G = params, J, gravity_nm
        self.dt, self.substeps = dt, substeps
        self.x = np.array([theta0, 0.0, 0.0])

    def _f(self, x: np.ndarray, u: float) -> np.ndarray:
        th, om, tau = x
        acc = (tau - self.p.d * om - self.p.k * th - self.G * math.cos(th)) / self.J
        return np.array([om, acc, (self.p.eta * u - tau) / self.p.T])

    @property
    def theta(self) -> float:
        return float(self.x[0])

    def step(self, u: float) -> float:
        h = self.dt / self.substeps
        x = self.x
        for _ in range(self.substeps):
            k1 = self._f(x, u)
            k2 = self._f(x + h / 2 * k1, u)
            k3 = self._f(x + h / 2 * k2, u)
            k4 = self._f(x + h * k3, u)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x
        return self.theta
