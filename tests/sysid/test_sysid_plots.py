"""Plots render to PNG from an identification result (look at them: tests write to tmp_path)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.csvdata import Segment
from softarm.sysid.design import SteppedSineSpec
from softarm.sysid.pipeline import identify
from softarm.sysid.plots import bode_figure, params_figure

M, R0, FS = 0.2, 0.3, 100.0
J = M / 4 * R0**2


def _result():  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(11)
    segs = []
    t0 = 0.0
    for pb in (0.5, 1.0, 1.5, 2.0, 2.5):
        p = AxisParams(0.3 + 0.1 * pb, 0.03, 0.02 + 0.01 * pb, 0.4 + 0.6 * pb)
        spec = SteppedSineSpec(
            fs_hz=FS, f_min_hz=0.4, f_max_hz=10.0, n_freq=12, prior=p, inertia_kg_m2=J,
            target_amp_rad=0.05, dp_amp_max_bar=0.4,
        )  # fmt: skip
        d = spec.build()
        for i, s in enumerate(d.segments):
            t, u = d.segment_input(i)
            y = lti.simulate_zoh(p, J, u, 1 / FS) + 5e-4 * rng.standard_normal(t.size)
            segs.append(Segment(pb, s.freq_hz, "both", t0 + t, u, u, y, y.copy()))
            t0 += t[-1] + 1.0
    return identify(segs, M, R0, zoh_rate_hz=FS)


def test_figures_render(tmp_path: Path) -> None:
    res = _result()
    out = Path(os.environ.get("SOFTARM_PLOT_DIR", tmp_path))
    for name, fig in (("bode", bode_figure(res, "alpha")), ("params", params_figure(res, "alpha"))):
        path = out / f"sysid_{name}.png"
        fig.savefig(path, dpi=90)
        assert path.stat().st_size > 10_000
    axes = bode_figure(res, "beta").axes
    assert len(axes) == 2 and len(axes[0].lines) >= 5  # one fitted curve per pbar
