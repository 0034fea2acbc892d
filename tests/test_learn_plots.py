"""``softarm learn``'s iteration figure: a planned p̄ gets its own row."""

from __future__ import annotations

import numpy as np

from softarm.tasks.learn_plots import iterations_figure


def _rec(it: int, pbar: np.ndarray) -> dict[str, object]:
    n = pbar.size
    t = 0.02 * np.arange(n)
    a = np.radians(30.0) * np.cos(t)
    return {
        "time_s": t.tolist(),
        "setpoint": {"alpha": a.tolist(), "beta": [0.0] * n},
        "measured": {"alpha": (a + 0.01).tolist(), "beta": [0.0] * n},
        "pbar_bar": pbar.tolist(),
        "truth_radius_m": None,
        "iteration": it,
    }


def test_a_planned_pbar_is_drawn_and_a_constant_one_is_not() -> None:
    path = 1.0 + 0.5 * np.sin(np.linspace(0, np.pi, 60)) ** 2
    fig = iterations_figure(_rec(0, path), _rec(10, path), 0.0, "t", with_pbar=True)
    assert len(fig.axes) == 3
    (line,) = fig.axes[2].get_lines()
    assert np.allclose(line.get_ydata(), path)
    flat = np.full(60, 1.0)
    assert len(iterations_figure(_rec(0, flat), _rec(10, flat), 0.0, "t").axes) == 2
