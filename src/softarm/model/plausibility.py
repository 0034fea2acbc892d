r"""Plausibility gates of an LPV model: physical ranges of η, T, d, k over the model's p̄ range.

A model that passes the file format can still be nonsense: a CSV with an inverted Δp column fits
η = 1.8e7 N·m/bar, T = 9.3e6 s, k = 1e-9 N·m/rad, and a polynomial k(p̄) can cross zero inside the
range. Such a model must never reach the controller or the learning certificate, so the gate runs
when a ``model.json`` is loaded (:meth:`LPVModel.load`) and right after identification. A failure
raises :class:`ImplausibleModelError` (a :class:`ModelFileError`, so every caller that handles bad
model files handles it) with one line naming the parameter, the p̄ where it fails and the allowed
range.

The gates, per axis, at every p̄ of a grid over ``pbar_range_bar`` (:data:`N_GRID` points plus the
real roots of each polynomial inside the range, so a sign change between grid points is caught),
with :math:`J_0 = (M/4) R_0^2` (no load: the largest resonance and damping ratio; a load lowers
both):

* **k > 0** everywhere: a joint with k ≤ 0 has no equilibrium; the structure
  :math:`1/(J s^2 + d s + k)` is then unstable.
* **η in (0, ETA_MAX]**: η > 0 is the sign convention of the Delta Representation (a positive
  Δp_i turns the arm towards positive i). :data:`ETA_MAX` = 1e3 N·m/bar is a bellows of 0.1 m²
  effective area acting at 0.1 m (1e5 Pa · 0.1 m² · 0.1 m), far larger than a soft arm's.
* **DC gain η/k in [DC_GAIN_MIN, DC_GAIN_MAX]** rad/bar: below 1e-3 rad/bar even a 10 bar pressure
  difference (a whole air supply) moves the arm less than 0.6°, it is not an actuated joint; above
  1e2 rad/bar a 0.013 bar (13 mbar, the resolution of a proportional valve) change sweeps the whole
  75° joint range. The twin identifies about 0.85 rad/bar.
* **Resonance** :math:`f_n = \sqrt{k/J_0}/(2\pi)` in [F_N_MIN_HZ, F_N_MAX_HZ] = [0.05, 200] Hz: one
  oscillation at 0.05 Hz lasts 20 s, longer than any pick-and-place motion, i.e. the joint does not
  carry the link (k = 1e-9 gives 6e-5 Hz); above 200 Hz the joint would be stiffer than a silicone
  cylinder of 5 cm radius and 2 cm length at the Shore-A ceiling (E ≈ 10 MPa, k ≈ 2.5e3 N·m/rad)
  carrying the paper's 0.2 kg link at 0.35 m (≈ 100 Hz), with a factor of 2. The twin: 5.5-5.9 Hz.
* **Damping ratio** :math:`\zeta = d / (2\sqrt{k J_0})` in (0, ZETA_MAX = 2]: d > 0 is passivity;
  the loss factor of elastomers stays below about 1.5 even for highly damped compounds, i.e. a
  material ζ ≤ 0.75, and the bellows' air flow adds damping of the same order; 2 is that with a
  margin. At ζ = 2 the two mechanical poles are 14× apart and no resonance is left, while the
  paper's Fig. 4 shows one at every level.
* **T in (0, T_MAX_S]**: a lag needs T > 0 to be causal and stable. Without data, :data:`T_MAX_S` =
  10 s (pneumatic lags of bellows fed by proportional valves are milliseconds to a fraction of a
  second). With data (after identification), T must also be resolvable: its corner
  1/(2πT) no lower than a tenth of the lowest measured frequency f_min, i.e. 2π f_min T ≤ 10. Beyond
  that the lag is a pure integrator over the whole measured band (its phase within 6° of −90°) and
  T cannot be told from η/T.
* **Gain consistent with the data** (after identification): at every level, the model's |G| at the
  lowest measured frequency is within a factor :data:`DC_RATIO_MAX` = 2 of the measured one. The
  fits' errors are ≤ 20 % on the twin's hold-out; a factor of 2 (6 dB) only fires when the model
  does not describe the data at all.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from softarm.model.errors import ModelFileError
from softarm.model.params import AXES, Axis

if TYPE_CHECKING:
    from softarm.model.lpv import LPVModel

N_GRID = 201
ETA_MAX = 1e3
DC_GAIN_MIN, DC_GAIN_MAX = 1e-3, 1e2
F_N_MIN_HZ, F_N_MAX_HZ = 0.05, 200.0
ZETA_MAX = 2.0
T_MAX_S = 10.0
T_RESOLVABLE = 10.0
DC_RATIO_MAX = 2.0

#: Measured points for the data checks: ``lowest[axis][pbar] = (freq_hz, G)`` at the lowest
#: frequency of each level, and ``f_min_hz`` the lowest measured frequency of the axis.
LowestPoints = Mapping[Axis, Mapping[float, tuple[float, complex]]]


class ImplausibleModelError(ModelFileError):
    """A model outside the physical ranges above (a :class:`ModelFileError`).

    Attributes
    ----------
    model : LPVModel or None
        The rejected model (set by the identification, to write it for inspection).
    """

    model: LPVModel | None = None


def _grid(model: LPVModel, axis: Axis) -> npt.NDArray[np.float64]:
    """p̄ grid over the model range plus the real roots of every polynomial inside it."""
    lo, hi = model.pbar_range_bar
    pts = [np.linspace(lo, hi, N_GRID)]
    am = model.axis(axis)
    for name in ("eta", "T", "d", "k"):
        c = getattr(am, name).coeffs
        if len(c) > 1 and any(c[1:]):
            try:
                with np.errstate(all="ignore"):
                    r = np.polynomial.polynomial.polyroots(c)
            except np.linalg.LinAlgError:  # coefficients overflow: the grid values are inf
                continue
            r = r.real[(np.abs(r.imag) < 1e-12) & (r.real >= lo) & (r.real <= hi)]
            pts.append(r)
    return np.unique(np.concatenate(pts))


def _first_bad(values: npt.NDArray[np.float64], lo: float, hi: float, lo_open: bool) -> int | None:
    ok = (values > lo if lo_open else values >= lo) & (values <= hi) & np.isfinite(values)
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if bad.size else None


def _fmt_range(lo: float, hi: float, lo_open: bool, unit: str) -> str:
    right = ")" if math.isinf(hi) else "]"
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{right} {unit}".rstrip()


def check_model(
    model: LPVModel,
    *,
    source: str = "model",
    lowest: LowestPoints | None = None,
    f_min_hz: Mapping[Axis, float] | None = None,
) -> None:
    """Refuse a physically implausible model (gates and their reasoning: module docstring).

    Parameters
    ----------
    model : LPVModel
        The model.
    source : str
        Named first in the message (the file, or "identification").
    lowest : mapping, optional
        Measured points at the lowest frequency of each level (see :data:`LowestPoints`).
    f_min_hz : mapping, optional
        Lowest measured frequency per axis [Hz] (enables the T-resolvability gate).

    Raises
    ------
    ImplausibleModelError
        One line: parameter, p̄ where it fails, value and allowed range.
    """
    j0 = model.inertia(0.0)
    for ax in AXES:
        p = _grid(model, ax)
        am = model.axis(ax)
        with np.errstate(all="ignore"):
            v = {n: np.asarray(getattr(am, n)(p), dtype=float) for n in ("eta", "T", "d", "k")}
            dc = v["eta"] / v["k"]
            fn = np.sqrt(v["k"] / j0) / (2 * math.pi)
            zeta = v["d"] / (2 * np.sqrt(v["k"] * j0))
        t_max = T_MAX_S
        t_why = ""
        if f_min_hz is not None and ax in f_min_hz:
            t_res = T_RESOLVABLE / (2 * math.pi * f_min_hz[ax])
            if t_res < t_max:
                t_max, t_why = t_res, f" (resolvable with f_min = {f_min_hz[ax]:g} Hz)"
        gates: Sequence[tuple[str, npt.NDArray[np.float64], float, float, bool, str, str]] = (
            ("k", v["k"], 0.0, math.inf, True, "N*m/rad", ""),
            ("eta", v["eta"], 0.0, ETA_MAX, True, "N*m/bar", ""),
            ("T", v["T"], 0.0, t_max, True, "s", t_why),
            ("d", v["d"], 0.0, math.inf, True, "N*m*s/rad", ""),
            ("DC gain eta/k", dc, DC_GAIN_MIN, DC_GAIN_MAX, False, "rad/bar", ""),
            ("resonance sqrt(k/J)/2pi", fn, F_N_MIN_HZ, F_N_MAX_HZ, False, "Hz", " (J at m = 0)"),
            ("damping ratio d/(2 sqrt(kJ))", zeta, 0.0, ZETA_MAX, True, "", " (J at m = 0)"),
        )
        for name, vals, lo, hi, lo_open, unit, why in gates:
            i = _first_bad(vals, lo, hi, lo_open)
            if i is not None:
                raise ImplausibleModelError(
                    f"{source}: implausible model: axes.{ax}.{name} = {vals[i]:.4g} {unit} at "
                    f"pbar = {p[i]:.4g} bar outside the allowed range "
                    f"{_fmt_range(lo, hi, lo_open, unit)}{why} (model range "
                    f"[{model.pbar_range_bar[0]:g}, {model.pbar_range_bar[1]:g}] bar)"
                )
        if lowest is not None and ax in lowest:
            _check_gain(model, ax, lowest[ax], source)


def _check_gain(
    model: LPVModel, ax: Axis, lowest: Mapping[float, tuple[float, complex]], source: str
) -> None:
    lo, hi = model.pbar_range_bar
    for pb, (f, g) in sorted(lowest.items()):
        if not lo <= pb <= hi:
            continue
        gm = abs(complex(model.frf(ax, [f], pb, extrapolate=True)[0]))
        ratio = gm / abs(g) if abs(g) > 0 else math.inf
        if not 1.0 / DC_RATIO_MAX <= ratio <= DC_RATIO_MAX:
            raise ImplausibleModelError(
                f"{source}: implausible model: axes.{ax} |G| at pbar = {pb:g} bar, {f:g} Hz is "
                f"{gm:.4g} rad/bar but the data give {abs(g):.4g} rad/bar (allowed ratio "
                f"[{1 / DC_RATIO_MAX:g}, {DC_RATIO_MAX:g}])"
            )
