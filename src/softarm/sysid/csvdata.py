"""Recorded stepped-sine data as CSV.

Format: optional metadata lines ``# key=value`` at the top (:data:`META_KEYS`; a ``#`` line without
``=`` is a comment), then a header line, exactly (whitespace around the commas allowed)::

    time_s,pbar_bar,freq_hz,dp_alpha_bar,dp_beta_bar,alpha_deg,beta_deg

then one row per sample at any logging rate: time [s] (strictly increasing over the file), p̄ [bar],
the excitation frequency of the segment [Hz], the applied Δp_α, Δp_β [bar] and the measured angles
[deg]. A segment excites one axis (the other Δp column is zero) or both. The file is split into
segments where (p̄, freq) changes, where the excited axes change, or at a gap in time longer than
``gap_factor`` times the median sample interval. Every problem raises :class:`DataFileError` with a
``file:line:column: message`` (column = 1-based character position of the field).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from softarm import fileload
from softarm.model.params import Axis

FloatArray = npt.NDArray[np.float64]
HEADER: tuple[str, ...] = (
    "time_s", "pbar_bar", "freq_hz", "dp_alpha_bar", "dp_beta_bar", "alpha_deg", "beta_deg",
)  # fmt: skip
Excitation = Literal["alpha", "beta", "both"]
_LABEL: dict[int, Excitation] = {1: "alpha", 2: "beta", 3: "both"}


class DataFileError(ValueError):
    """A data file is malformed; the message starts with ``file:line:column:``."""


@dataclass(frozen=True)
class Segment:
    """One excitation segment (SI units inside: angles in rad).

    Attributes
    ----------
    pbar_bar, freq_hz : float
        Stiffness level [bar] and excitation frequency [Hz].
    excited : {"alpha", "beta", "both"}
        Excited axes.
    t_s, dp_alpha_bar, dp_beta_bar, alpha_rad, beta_rad : ndarray
        Samples: time [s], applied Δp [bar], measured angles [rad].
    first_line : int
        Line of the first sample in the source file (0 if not from a file).
    timing : (float or None, float), optional
        ``(zoh_rate_hz, delay_s)`` the estimator applies to this segment (the recording's timing,
        :mod:`softarm.sysid.hold`); None: the caller's options.
    """

    pbar_bar: float
    freq_hz: float
    excited: Excitation
    t_s: FloatArray
    dp_alpha_bar: FloatArray
    dp_beta_bar: FloatArray
    alpha_rad: FloatArray
    beta_rad: FloatArray
    first_line: int = 0
    timing: tuple[float | None, float] | None = None

    @property
    def axes(self) -> tuple[Axis, ...]:
        """The excited axes as a tuple."""
        return ("alpha", "beta") if self.excited == "both" else (self.excited,)

    @property
    def n_periods(self) -> float:
        """Periods spanned, counting the last sample's interval."""
        dt = float(np.median(np.diff(self.t_s))) if self.t_s.size > 1 else 0.0
        return (float(self.t_s[-1] - self.t_s[0]) + dt) * self.freq_hz

    def input(self, axis: Axis) -> FloatArray:
        """Applied Δp of ``axis`` [bar]."""
        return self.dp_alpha_bar if axis == "alpha" else self.dp_beta_bar

    def output(self, axis: Axis) -> FloatArray:
        """Measured angle of ``axis`` [rad]."""
        return self.alpha_rad if axis == "alpha" else self.beta_rad


def _err(path: str, line: int, col: int, msg: str) -> DataFileError:
    return DataFileError(f"{path}:{line}:{col}: {msg}")


def _fields(line: str) -> list[tuple[int, str]]:
    out, pos = [], 0
    for part in line.split(","):
        lead = len(part) - len(part.lstrip())
        out.append((pos + lead + 1, part.strip()))
        pos += len(part) + 1
    return out


#: Allowed range of each column (lo, hi, unit, reason). A value outside is a data error: it cannot
#: be a measurement of this kind of arm, and it would overflow the estimator (1e300² = inf).
LIMITS: dict[str, tuple[float, float, str, str]] = {
    "time_s": (-1e10, 1e10, "s", "|t| <= 1e10 s holds Unix time stamps up to the year 2286"),
    "freq_hz": (0.0, 1e4, "Hz", "the Nyquist frequency of the fastest pressure loop (20 kHz)"),
    "dp_alpha_bar": (-10.0, 10.0, "bar", "|Δp| cannot exceed a 10 bar compressed-air supply"),
    "dp_beta_bar": (-10.0, 10.0, "bar", "|Δp| cannot exceed a 10 bar compressed-air supply"),
    "alpha_deg": (-180.0, 180.0, "deg", "a joint angle"),
    "beta_deg": (-180.0, 180.0, "deg", "a joint angle"),
}
PBAR_PHYSICAL_BAR: tuple[float, float] = (0.0, 10.0)
"""p̄ range [bar] used without an arm description: at most the pressure of a compressed-air
supply (10 bar, the upper end of ISO 8573 factory networks); a bellows cannot hold more."""
MAX_CSV_BYTES = 1 << 30
"""Size limit of a data file [bytes]: a 2,570 s stepped sine logged at 1 kHz is about 200 MB."""
_UNITS = ((1e3, "mbar"), (1e2, "kPa"), (1e5, "Pa"))
META_KEYS: dict[str, tuple[float, float, bool, str]] = {
    "input_hold_hz": (0.0, 1e5, True, "rate of the zero-order hold on the applied Δp [Hz]"),
    "latency_s": (0.0, 1.0, False, "measurement (motion-capture) latency of the angles [s]"),
    "sample_rate_hz": (0.0, 1e5, True, "logging rate of the rows [Hz]"),
}
"""Timing keys of the ``# key=value`` lines: (lo, hi, lo excluded, meaning). ``input_hold_hz`` also
takes ``none`` (a continuous input). Rates up to the 1e5 Hz of the fastest data acquisition; a
latency up to 1 s (beyond any motion-capture system; a pneumatic transport delay is not a
latency)."""


@dataclass(frozen=True)
class DataFile:
    """A read data file: its segments and its metadata lines.

    Attributes
    ----------
    segments : list of Segment
        In file order (``timing`` not set).
    meta : dict
        Stated timing keys (:data:`META_KEYS`) → value (None for ``input_hold_hz=none``).
    meta_lines : dict
        Key → line number of its ``#`` line.
    unknown_keys : list of str
        ``key (line N)`` of ``#`` lines with an unknown key (ignored; a caller warns).
    """

    segments: list[Segment]
    meta: dict[str, float | None]
    meta_lines: dict[str, int]
    unknown_keys: list[str]


def load_csv(
    path: str | os.PathLike[str],
    *,
    min_periods: float = 6.0,
    gap_factor: float = 5.0,
    pbar_range_bar: tuple[float, float] | None = None,
) -> list[Segment]:
    """Read, validate and split a data file into segments (:func:`read_csv` without metadata)."""
    return read_csv(
        path, min_periods=min_periods, gap_factor=gap_factor, pbar_range_bar=pbar_range_bar
    ).segments


def read_csv(
    path: str | os.PathLike[str],
    *,
    min_periods: float = 6.0,
    gap_factor: float = 5.0,
    pbar_range_bar: tuple[float, float] | None = None,
) -> DataFile:
    """Read, validate and split a data file into segments, with its metadata lines.

    Parameters
    ----------
    path : path-like
        The CSV file (UTF-8, a byte-order mark is accepted).
    min_periods : float
        Minimum periods per segment (settling plus at least two measured).
    gap_factor : float
        A time step above ``gap_factor`` times the median step starts a new segment.
    pbar_range_bar : (float, float), optional
        Allowed p̄ [bar], e.g. ``arm.pbar_range_bar``; default :data:`PBAR_PHYSICAL_BAR`.

    Returns
    -------
    DataFile

    Raises
    ------
    DataFileError
        ``file:line:column: message``; values outside :data:`LIMITS` (or the p̄ range) name the
        allowed range, a p̄ column that looks like mbar/kPa/Pa or that varies within a segment
        (a measured, noisy pressure) says so; a bad metadata value names the key and its range.
    """
    name = str(path)
    lines = _read_lines(path, name)
    meta, meta_lines, unknown, n_meta = _metadata(lines, name)
    if n_meta >= len(lines) or not lines[n_meta].strip():
        raise _err(name, n_meta + 1, 1, f"missing header; expected: {','.join(HEADER)}")
    _check_header(lines[n_meta].rstrip("\r"), name, n_meta + 1)
    prange = PBAR_PHYSICAL_BAR if pbar_range_bar is None else tuple(pbar_range_bar)
    rows: list[list[float]] = []
    line_no: list[int] = []
    for n, raw_line in enumerate(lines[n_meta + 1 :], start=n_meta + 2):
        line = raw_line.rstrip("\r")
        if not line.strip():
            continue
        fields = _fields(line)
        if len(fields) != len(HEADER):
            col = fields[len(HEADER)][0] if len(fields) > len(HEADER) else len(line) + 1
            raise _err(name, n, col, f"expected {len(HEADER)} fields, got {len(fields)}")
        vals = [_value(name, n, col, txt, colname, prange)
                for (col, txt), colname in zip(fields, HEADER, strict=True)]  # fmt: skip
        if rows and vals[0] <= rows[-1][0]:
            raise _err(name, n, fields[0][0], f"time_s {vals[0]!r} is not increasing")
        rows.append(vals)
        line_no.append(n)
    if not rows:
        raise _err(name, n_meta + 2, 1, "no data rows")
    data = np.array(rows)
    lines_arr = np.array(line_no)
    _check_time_unit(data, lines_arr, meta, meta_lines, name)
    _check_pbar_constant(data, lines_arr, name, min_periods)
    segs = _split(data, lines_arr, name, gap_factor)
    for s in segs:
        if s.n_periods < min_periods - 1e-9:
            raise _err(
                name, s.first_line, 1,
                f"segment at pbar_bar={s.pbar_bar:g}, freq_hz={s.freq_hz:g} spans "
                f"{s.n_periods:.3g} periods, need at least {min_periods:g}",
            )  # fmt: skip
    return DataFile(segs, meta, meta_lines, unknown)


def _metadata(
    lines: list[str], name: str
) -> tuple[dict[str, float | None], dict[str, int], list[str], int]:
    """The leading ``#`` lines: (values, line numbers, unknown keys, number of lines)."""
    meta: dict[str, float | None] = {}
    where: dict[str, int] = {}
    unknown: list[str] = []
    n = 0
    while n < len(lines) and lines[n].lstrip().startswith("#"):
        text = lines[n].rstrip("\r")
        body = text.lstrip()[1:]
        n += 1
        if "=" not in body:
            continue  # a comment
        key_txt, val_txt = body.split("=", 1)
        key, col = key_txt.strip(), len(text) - len(text.lstrip()) + 3 + len(key_txt)
        col += len(val_txt) - len(val_txt.lstrip())
        if key not in META_KEYS:
            unknown.append(f"{key} (line {n})")
            continue
        if key in meta:
            raise _err(name, n, 1, f"{key} stated twice (lines {where[key]} and {n})")
        meta[key], where[key] = _meta_value(name, n, col, key, val_txt.strip()), n
    return meta, where, unknown, n


def _meta_value(name: str, n: int, col: int, key: str, txt: str) -> float | None:
    lo, hi, open_lo, what = META_KEYS[key]
    if key == "input_hold_hz" and txt.lower() == "none":
        return None
    try:
        v = float(txt)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and (lo < v if open_lo else lo <= v) and v <= hi):
        rng = f"{'(' if open_lo else '['}{lo:g}, {hi:g}]"
        extra = " or none" if key == "input_hold_hz" else ""
        raise _err(name, n, col, f"{key} must be a number in {rng}{extra} ({what}), got {txt!r}")
    return v


def _read_lines(path: str | os.PathLike[str], name: str) -> list[str]:
    try:
        size = os.stat(path).st_size
        if size > MAX_CSV_BYTES:
            raise _err(name, 1, 1, f"file of {size} bytes exceeds the limit of {MAX_CSV_BYTES}")
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise DataFileError(f"{name}:1:1: cannot read file: {exc.strerror or exc}") from None
    try:
        text = fileload.decode_utf8(raw, name)
    except fileload.FileLoadError as exc:
        off = exc.offset or 0
        bad_line = raw.count(b"\n", 0, off) + 1
        col = off - (raw.rfind(b"\n", 0, off) + 1) + 1
        raise _err(
            name, bad_line, col, f"file is not valid UTF-8 text (byte offset {off})"
        ) from None
    lines = text.split("\n")
    if not lines[0].strip():
        raise _err(name, 1, 1, f"missing header; expected: {','.join(HEADER)}")
    return lines


def _check_header(line: str, name: str, n: int = 1) -> None:
    header = _fields(line)
    for i, want in enumerate(HEADER):
        if i >= len(header):
            raise _err(name, n, len(line) + 1, f"missing column {want!r}")
        if header[i][1] != want:
            raise _err(name, n, header[i][0], f"expected column {want!r}, got {header[i][1]!r}")
    if len(header) > len(HEADER):
        raise _err(name, n, header[len(HEADER)][0], f"unexpected column {header[len(HEADER)][1]!r}")


def _value(name: str, n: int, col: int, txt: str, colname: str, prange: tuple[float, ...]) -> float:
    """One field as a number inside its allowed range (``DataFileError`` otherwise)."""
    try:
        v = float(txt)
    except ValueError:
        raise _err(name, n, col, f"non-numeric value {txt!r} in column {colname}") from None
    if not math.isfinite(v):
        raise _err(name, n, col, f"{txt!r} in column {colname} is not a finite number")
    if colname == "pbar_bar":
        lo, hi = prange
        if not lo <= v <= hi:
            src = "arm.pbar_range_bar" if prange != PBAR_PHYSICAL_BAR else "a 10 bar air supply"
            unit = next((u for f, u in _UNITS if lo <= v / f <= hi and v >= 10 * hi), None)
            hint = f"; the value looks like {unit}: give p̄ in bar" if unit else ""
            raise _err(name, n, col, f"pbar_bar {v:g} outside the allowed range [{lo:g}, {hi:g}] "
                       f"bar ({src}){hint}")  # fmt: skip
        return v
    lo, hi, unit, why = LIMITS[colname]
    if colname == "freq_hz" and not v > 0:
        raise _err(name, n, col, f"freq_hz must be > 0, got {v!r}")
    if not lo <= v <= hi:
        msg = f"{colname} {v:g} outside the allowed range [{lo:g}, {hi:g}] {unit} ({why})"
        raise _err(name, n, col, msg)
    return v


_TIME_UNITS = ((1e3, "ms"), (1e6, "µs"))
"""Time units a logger writes instead of seconds: (steps per second, name)."""


def _check_time_unit(
    data: FloatArray,
    line_no: npt.NDArray[np.int_],
    meta: dict[str, float | None],
    meta_lines: dict[str, int],
    name: str,
) -> None:
    """A ``time_s`` column in ms (or µs): its median step ~1000× what a stated
    ``sample_rate_hz`` gives, or, unstated, fewer than 2 samples per period of the highest
    ``freq_hz`` where the column read in ms would give a plausible log (≥ 4 samples per period)."""
    if data.shape[0] < 2:
        return
    step = float(np.median(np.diff(data[:, 0])))
    f_top = float(data[:, 2].max())
    stated = meta.get("sample_rate_hz")
    for factor, unit in _TIME_UNITS:
        if stated is not None:
            ratio = step * stated / factor
            if not 1 / 3 <= ratio <= 3:
                continue
            why = (f"but # sample_rate_hz={stated:g} (line {meta_lines['sample_rate_hz']}) "
                   f"means {1 / stated:.3g} s steps")  # fmt: skip
        elif step * f_top > 0.5 and step / factor * f_top <= 0.25:
            why = (f"({1 / step:.3g} Hz logging): under 2 samples per period at "
                   f"freq_hz={f_top:g}, too few to measure a sine")  # fmt: skip
        else:
            continue
        raise _err(
            name, int(line_no[1]), 1,
            f"time_s steps by a median {step:.4g} s {why}; the time stamps look like {unit} "
            f"({step / factor:.4g} s steps, {factor / step:.4g} Hz): give time_s in seconds",
        )  # fmt: skip


def _check_pbar_constant(
    data: FloatArray, line_no: npt.NDArray[np.int_], name: str, min_periods: float
) -> None:
    """p̄ changing at the same frequency after less than ``min_periods``: a measured, noisy p̄."""
    t, p, f = data[:, 0], data[:, 1], data[:, 2]
    brk = np.flatnonzero((p[1:] != p[:-1]) | (f[1:] != f[:-1])) + 1
    ends = [*brk.tolist(), len(t)]
    for i, j in itertools.pairwise([0, *ends]):
        same_f_change = (i > 0 and f[i - 1] == f[i]) or (j < len(t) and f[j] == f[i])
        if not same_f_change or (t[j - 1] - t[i]) * f[i] >= min_periods - 1:
            continue
        lo, hi = i, j - 1
        while lo > 0 and f[lo - 1] == f[i]:
            lo -= 1
        while hi + 1 < len(f) and f[hi + 1] == f[i]:
            hi += 1
        run = p[lo : hi + 1]
        raise _err(
            name, int(line_no[i]), 1,
            f"pbar_bar varies within the segment at freq_hz={f[i]:g} (lines {line_no[lo]}-"
            f"{line_no[hi]}: {np.unique(run).size} distinct values, {run.min():g} to "
            f"{run.max():g} bar, std {run.std():.2g} bar): it looks like a measured, noisy "
            "pressure; the column must hold the commanded stiffness level, one constant value "
            "per segment",
        )  # fmt: skip


def _split(data: FloatArray, line_no: npt.NDArray[np.int_], name: str, gap: float) -> list[Segment]:
    t = data[:, 0]
    dt = np.diff(t)
    med = float(np.median(dt)) if dt.size else 0.0
    brk = np.zeros(len(t), dtype=bool)
    brk[0] = True
    if dt.size:
        brk[1:] = (dt > gap * med) | (data[1:, 1] != data[:-1, 1]) | (data[1:, 2] != data[:-1, 2])
    starts: list[int] = [*(int(i) for i in np.flatnonzero(brk)), len(t)]
    out: list[Segment] = []
    for a, b in itertools.pairwise(starts):
        code = (data[a:b, 3] != 0).astype(int) + 2 * (data[a:b, 4] != 0).astype(int)
        if not np.any(code):
            raise _err(name, int(line_no[a]), 1, "segment has no excitation (both dp columns 0)")
        for lo, hi, lab in _runs(code, t[a:b], float(data[a, 2])):
            sl = slice(a + lo, a + hi)
            out.append(
                Segment(
                    float(data[a, 1]), float(data[a, 2]), _LABEL[lab], t[sl].copy(),
                    data[sl, 3].copy(), data[sl, 4].copy(), np.deg2rad(data[sl, 5]),
                    np.deg2rad(data[sl, 6]), int(line_no[a + lo]),
                )
            )  # fmt: skip
    return out


def _runs(code: npt.NDArray[np.int_], t: FloatArray, freq: float) -> list[tuple[int, int, int]]:
    """Runs of equal excitation; zero rows join their neighbours, runs < 1 period are merged."""
    filled = code.copy()
    nz = np.flatnonzero(filled)
    filled[: nz[0]] = filled[nz[0]]
    for i in range(nz[0] + 1, filled.size):
        if filled[i] == 0:
            filled[i] = filled[i - 1]
    bounds: list[int] = [0, *(int(i) + 1 for i in np.flatnonzero(np.diff(filled))), filled.size]
    runs: list[list[int]] = [[lo, hi, int(filled[lo])] for lo, hi in itertools.pairwise(bounds)]
    merged: list[list[int]] = []
    for run in runs:
        short = (t[run[1] - 1] - t[run[0]]) * freq < 1.0
        if merged and (short or run[2] == merged[-1][2]):
            merged[-1][1] = run[1]
            merged[-1][2] |= run[2]
        elif merged and (t[merged[-1][1] - 1] - t[merged[-1][0]]) * freq < 1.0:
            run[0] = merged[-1][0]
            run[2] |= merged[-1][2]
            merged[-1] = run
        else:
            merged.append(run)
    return [(lo, hi, lab) for lo, hi, lab in merged]


def write_csv(
    path: str | os.PathLike[str],
    segments: Sequence[Segment],
    meta: Mapping[str, float | None] | None = None,
) -> None:
    """Write segments in the format read by :func:`load_csv` (angles converted to degrees).

    Samples with a non-finite angle (motion-capture dropouts) are left out: the format holds only
    finite numbers, and :func:`load_csv` accepts the resulting non-uniform time stamps. ``meta``
    (keys of :data:`META_KEYS`; None written as ``none``) goes first as ``# key=value`` lines.
    """
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        for key, val in (meta or {}).items():
            if key not in META_KEYS:
                raise ValueError(f"unknown metadata key {key!r}; known: {', '.join(META_KEYS)}")
            fh.write(f"# {key}={'none' if val is None else repr(float(val))}\n")
        fh.write(",".join(HEADER) + "\n")
        for s in segments:
            cols = (
                s.t_s, np.full(s.t_s.size, s.pbar_bar), np.full(s.t_s.size, s.freq_hz),
                s.dp_alpha_bar, s.dp_beta_bar, np.rad2deg(s.alpha_rad), np.rad2deg(s.beta_rad),
            )  # fmt: skip
            ok = np.all(np.isfinite(np.vstack(cols)), axis=0)
            for row in zip(*(c[ok] for c in cols), strict=True):
                fh.write(",".join(repr(float(v)) for v in row) + "\n")
