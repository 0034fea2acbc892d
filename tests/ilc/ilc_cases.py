"""Shared ILC test cases: the paper's nominal closed loop and an aggressive reference."""

from __future__ import annotations

import numpy as np

DT = 0.02  # 50 Hz outer loop [s]
N = 139  # one 2.78 s cycle at 50 Hz


def smooth_reference(n: int = N, dt: float = DT) -> np.ndarray:
    """Samples r_0..r_n [rad]: 0 → 60° in 0.3 s (smoothstep) at 0.4 s, back to 0 at 1.6 s."""
    t = np.arange(n + 1) * dt

    def s(t0: float) -> np.ndarray:
        x = np.clip((t - t0) / 0.3, 0.0, 1.0)
        return x * x * (3 - 2 * x)

    return np.radians(60.0) * (s(0.4) - s(1.6))


def serial_output(P_true: np.ndarray, r: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Lifted output y_1..y_N of the serial loop from rest: the plant sees r_k + u_k."""
    n = P_true.shape[0]
    return P_true @ (u + r[:n])
