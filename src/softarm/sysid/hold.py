r"""Timing of recorded data: the input hold seen in the Δp columns, the stated timing keys.

**Which zero-order-hold correction a recording needs.** The estimator relates the logged rows
:math:`u_n = u(t_n)` to the logged angles. The plant, however, sees the *continuous* input. Three
cases cover practice (a row's value is taken to be applied from its time stamp on):

* the Δp columns change at every row and nothing is stated: samples of a continuous input, no
  correction (a hold at the logging rate looks exactly like this in the data: state it);
* the input is held (piecewise constant) at :math:`f_h` and the logging rate :math:`f_s` is a
  multiple of it, with every hold instant on a row: the continuous input is then *exactly* the
  zero-order hold of the rows at :math:`f_s` — the correction is the ZOH at :math:`f_s`, not at
  :math:`f_h` (a 50 Hz hold logged at 200 Hz needs the 200 Hz factor; the 50 Hz factor would add
  16° at 6 Hz);
* the input is held at a rate that is a multiple of the logging rate (valve commands at 1 kHz logged
  at 200 Hz): each row is the value applied for the next :math:`1/f_h`: ZOH at :math:`f_h`.

Both held cases are one rule: the ZOH at the rate of the finest grid that holds both the rows and
the hold instants, :math:`\operatorname{lcm}(f_s, f_h)` (:func:`correction_rate`). For rates that
are not in a small-integer ratio the hold instants fall between the rows at varying offsets whose
mean cancels the hold's half-step lag to first order, and no correction is applied.

**Inference from the data** (:func:`infer_hold`). In a held input consecutive rows repeat exactly
and the value changes on a regular lattice: run lengths (rows between changes) are
:math:`\lfloor f_s/f_h \rfloor` or :math:`\lceil f_s/f_h \rceil`, apart from a held value that
repeats. A continuous input changes at (almost) every row; a coarsely quantised one repeats near the
sine's peaks, irregularly. The rule: the excited Δp channel of every segment contributes its run
lengths; if at least half of the runs are single rows the input is continuous; otherwise it is held
when at least :data:`REGULAR_FRACTION` of the runs have one of the two lattice lengths, the rate
being the number of changes per second over those runs; anything else is reported as irregular
(treated as continuous, with a warning).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Literal

import numpy as np

from softarm.sysid.csvdata import Segment

REGULAR_FRACTION = 0.9
"""Share of runs on the hold lattice needed to call the input held (the rest: repeated values)."""
RATE_RTOL = 0.01
"""Relative tolerance between a stated and a measured rate (1 %: a logger's clock error is ~1e-4,
the estimate of a hold rate from ≥ 100 changes is better than 1e-3)."""
MAX_RATIO_DENOMINATOR = 20
"""Largest q of a rate ratio p/q still treated as commensurate (the grids meet every q steps)."""

HoldKind = Literal["held", "continuous", "irregular", "unknown"]


@dataclass(frozen=True)
class HoldInference:
    r"""What the Δp columns of a recording show.

    Attributes
    ----------
    kind : {"held", "continuous", "irregular", "unknown"}
        Piecewise constant on a regular lattice, changing at (almost) every row, repeating
        irregularly (e.g. quantised), or too few samples to tell.
    hold_hz : float or None
        Measured update rate of a held input [Hz].
    sample_rate_hz : float
        Median logging rate [Hz].
    single_row_fraction : float
        Share of runs (rows between changes) that are a single row.
    hold_rtol : float
        Resolution of ``hold_hz`` (relative): a hold instant is seen at the first row after it,
        up to one row :math:`1/f_s` late, and each time stamp carries its jitter, so the span of
        the lattice runs of segment j is known to :math:`1/f_s + 3 \sigma_{\Delta t}`
        (:math:`\sigma_{\Delta t}` the std of the time steps near the median) and
        :math:`\delta f_h / f_h \le \sum_j (1/f_s + 3\sigma_{\Delta t}) / \sum_j S_j`
        over the spans :math:`S_j` [s]; NaN unless held.
    lattice_hz : float or None
        :math:`f_s q / p` [Hz] when ``hold_hz`` is within ``hold_rtol`` of a ratio
        :math:`f_s / f_h = p / q` (q <= ``MAX_RATIO_DENOMINATOR``) *and* the runs repeat with
        that period: every q consecutive lattice runs span exactly p rows (a rate near but not
        at the ratio, e.g. 200/π Hz at 200 Hz against 22/7, drifts by a row somewhere).
    """

    kind: HoldKind
    hold_hz: float | None
    sample_rate_hz: float
    single_row_fraction: float
    hold_rtol: float = math.nan
    lattice_hz: float | None = None


@dataclass(frozen=True)
class Timing:
    """Timing of one recording as used by the estimator, and where each value came from.

    Attributes
    ----------
    zoh_rate_hz : float or None
        ZOH correction rate passed to the estimator (None: no correction).
    latency_s : float
        Measurement latency removed by the estimator [s].
    sample_rate_hz : float
        Logging rate [Hz] (stated, else the median of the time steps).
    input_hold_hz : float or None
        Hold rate [Hz] (stated or inferred; None: continuous input).
    source : dict
        ``"stated"``, ``"inferred"`` or ``"default"`` per key.
    warnings : list of str
        Contradictions between stated values and the data.
    inference : HoldInference
        What the data show.
    """

    zoh_rate_hz: float | None
    latency_s: float
    sample_rate_hz: float
    input_hold_hz: float | None
    source: dict[str, str]
    inference: HoldInference
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Plain data for ``metrics.json``."""
        return {
            "zoh_rate_hz": self.zoh_rate_hz,
            "latency_s": self.latency_s,
            "sample_rate_hz": self.sample_rate_hz,
            "input_hold_hz": self.input_hold_hz,
            "source": dict(self.source),
            "inferred": {
                "kind": self.inference.kind,
                "hold_hz": self.inference.hold_hz,
                "hold_rtol": self.inference.hold_rtol,
                "lattice_hz": self.inference.lattice_hz,
                "sample_rate_hz": self.inference.sample_rate_hz,
            },
            "warnings": list(self.warnings),
        }


def infer_hold(segments: Sequence[Segment]) -> HoldInference:
    """Infer the input hold from the excited Δp channels (rule in the module docstring)."""
    runs: list[np.ndarray] = []
    spans: list[float] = []
    steps: list[np.ndarray] = []
    for seg in segments:
        if seg.t_s.size > 1:
            steps.append(np.diff(seg.t_s))
        for ax in seg.axes:
            u = seg.input(ax)
            change = np.flatnonzero(u[1:] != u[:-1]) + 1
            if change.size >= 2:
                runs.append(np.diff(change))
                spans.append(float(seg.t_s[change[-1]] - seg.t_s[change[0]]))
    fs = _sample_rate(np.concatenate(steps)) if steps else math.nan
    if not runs:
        return HoldInference("unknown", None, fs, math.nan)
    lengths = np.concatenate(runs)
    single = float(np.mean(lengths == 1))
    if lengths.size < 20:
        return HoldInference("unknown", None, fs, single)
    if single >= 0.5:
        return HoldInference("continuous", None, fs, single)
    ratio = lengths.size / (sum(spans) * fs)  # changes per row ≈ f_h / f_s
    lo, hi = math.floor(1.0 / ratio), math.ceil(1.0 / ratio)
    regular = (lengths == lo) | (lengths == hi)
    if float(np.mean(regular)) < REGULAR_FRACTION:
        return HoldInference("irregular", None, fs, single)
    hold = float(np.sum(regular)) / (float(np.sum(lengths[regular])) / fs)
    all_steps = np.concatenate(steps)
    near = all_steps[np.abs(all_steps - np.median(all_steps)) < 0.5 * np.median(all_steps)]
    sd = float(np.std(near)) if near.size > 1 else 0.0
    rtol = len(runs) * (1.0 / fs + 3.0 * sd) / max(sum(spans), 1e-300)
    return HoldInference("held", _nice(hold), fs, single, rtol, _lattice(runs, fs, hold, rtol))


def _lattice(runs: Sequence[np.ndarray], fs: float, hold: float, rtol: float) -> float | None:
    """The exact hold f_s q / p of a periodic run pattern (``HoldInference.lattice_hz``)."""
    ratio = Fraction(fs / hold).limit_denominator(MAX_RATIO_DENOMINATOR)
    p, q = ratio.numerator, ratio.denominator
    if abs(float(ratio) * hold - fs) > max(rtol, 1e-5) * fs:
        return None
    lo, hi = math.floor(p / q), math.ceil(p / q)
    n_windows = 0
    for r in runs:
        if r.size < q:
            continue
        ok = (r == lo) | (r == hi)
        sums = np.convolve(r, np.ones(q, dtype=int), mode="valid")
        clean = np.convolve(ok.astype(int), np.ones(q, dtype=int), mode="valid") == q
        if np.any(sums[clean] != p):
            return None
        n_windows += int(np.sum(clean))
    return fs * q / p if n_windows > 0 else None


def _sample_rate(steps: np.ndarray) -> float:
    """Logging rate: the mean of the steps near the median (dropouts, i.e. missing rows, left
    out; the mean removes the rounding of time stamps written with few decimals)."""
    med = float(np.median(steps))
    return _nice(1.0 / float(np.mean(steps[np.abs(steps - med) < 0.5 * med])))


def _nice(rate_hz: float) -> float:
    """A measured rate to 7 significant digits (time stamps written with ~1e-9 relative error)."""
    return float(f"{rate_hz:.7g}")


def correction_rate(sample_rate_hz: float, hold_hz: float | None) -> float | None:
    """ZOH correction rate lcm(f_s, f_h) for a hold ``hold_hz`` logged at ``sample_rate_hz``.

    None for a continuous input or rates not in a ratio p/q with q <= MAX_RATIO_DENOMINATOR
    (within 1e-5 relative: measured rates carry 7 significant digits; 22/7 is not π).
    """
    if hold_hz is None:
        return None
    ratio = Fraction(sample_rate_hz / hold_hz).limit_denominator(MAX_RATIO_DENOMINATOR)
    if abs(float(ratio) * hold_hz - sample_rate_hz) > 1e-5 * sample_rate_hz:
        return None
    return float(hold_hz * ratio.numerator)  # f_h p = f_s q = lcm


def _snap(inf: HoldInference) -> float | None:
    r"""The inferred hold: its periodic lattice rate ``lattice_hz`` when it has one, else the
    measured ``hold_hz``. A 50 Hz hold logged at 125 Hz measures 50.0068 Hz from the runs
    (each segment's lattice runs start and end within a row of a hold instant): 1.4e-4 off,
    beyond the 1e-5 of :func:`correction_rate`, within its resolution ``hold_rtol`` of 1.4e-3,
    and its runs (3, 2) repeat exactly every 5 rows: 50 Hz.
    """
    return inf.lattice_hz if inf.lattice_hz is not None else inf.hold_hz


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= RATE_RTOL * max(abs(a), abs(b))


def resolve_timing(
    segments: Sequence[Segment],
    stated: Mapping[str, float | None],
    origin: Mapping[str, str] | None = None,
    name: str = "data",
) -> Timing:
    """Timing of one recording from its stated keys and the data.

    Parameters
    ----------
    segments : sequence of Segment
        The recording.
    stated : mapping
        Stated values: ``input_hold_hz`` (None: a continuous input), ``latency_s``,
        ``sample_rate_hz``; an absent key is not stated.
    origin : mapping, optional
        Where each stated key came from (default ``"stated"``: the file's ``#`` lines; e.g.
        ``"config"`` for a configuration override).
    name : str
        File name for the warnings.

    Returns
    -------
    Timing
        A stated value is used even when the data contradict it; the contradiction is in
        ``warnings``. The latency defaults to 0 (it cannot be seen in the data).
    """
    inf = infer_hold(segments)
    src = {k: (origin or {}).get(k, "stated") for k in stated}
    warn: list[str] = []
    fs = inf.sample_rate_hz
    s_fs = stated.get("sample_rate_hz")
    if s_fs is not None:
        if math.isfinite(fs) and not _close(s_fs, fs):
            warn.append(f"{name}: sample_rate_hz={s_fs:g} contradicts the time stamps "
                        f"(median step {1 / fs:.6g} s: {fs:.6g} Hz); using {s_fs:g}")  # fmt: skip
        fs = float(s_fs)
    else:
        src["sample_rate_hz"] = "inferred"
    if "input_hold_hz" in stated:
        hold = stated["input_hold_hz"]
        warn += _hold_contradiction(hold, inf, fs, name)
    else:
        hold = _snap(inf)
        src["input_hold_hz"] = "inferred"
        if inf.kind == "irregular":
            warn.append(f"{name}: the Δp columns repeat irregularly (quantised?); treated as a "
                        "continuous input: state '# input_hold_hz=F' if it is held")  # fmt: skip
    lat = stated.get("latency_s")
    if lat is None:
        lat, src["latency_s"] = 0.0, "default"
    return Timing(correction_rate(fs, hold), float(lat), fs, hold, src, inf, warn)


def _hold_contradiction(hold: float | None, inf: HoldInference, fs: float, name: str) -> list[str]:
    said = "none" if hold is None else f"{hold:g}"
    if inf.kind == "held" and inf.hold_hz is not None:
        if hold is None or not _close(hold, inf.hold_hz):
            return [f"{name}: input_hold_hz={said} contradicts the data: Δp is piecewise constant "
                    f"at {inf.hold_hz:.4g} Hz; using input_hold_hz={said}"]  # fmt: skip
    elif inf.kind == "continuous" and hold is not None and hold < fs * (1 - RATE_RTOL):
        share = f"{inf.single_row_fraction:.0%} of the runs are one row at {fs:.4g} Hz"
        return [f"{name}: input_hold_hz={said} contradicts the data: Δp changes at almost every "
                f"row ({share}), a hold slower than the logging would repeat rows; using "
                f"input_hold_hz={said}"]  # fmt: skip
    return []
