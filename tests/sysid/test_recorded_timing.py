"""Timing of recorded data: hold inference, the ZOH rate it implies, metadata lines, warnings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tests.sysid.recorded_arm import Recording

from softarm.sysid.csvdata import HEADER, DataFileError, read_csv
from softarm.sysid.hold import correction_rate, infer_hold, resolve_timing

SMALL = {"levels_bar": (1.0, 1.2), "freqs_hz": (0.5, 1.0, 2.0, 5.0), "n_periods": 6}


def _rec(tmp_path: Path, fs: float, hold: float | None, **kw: object) -> Path:
    name = f"r{fs:g}_{hold}.csv"
    return Recording(fs, hold, **{**SMALL, **kw}).write(tmp_path / name)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("fs", "hold", "kind", "hold_hz"),
    [(200, 50, "held", 50.0), (100, 50, "held", 50.0), (200, None, "continuous", None),
     (100, None, "continuous", None), (150, 50, "held", 50.0)],
)  # fmt: skip
def test_hold_is_inferred_from_the_dp_columns(
    tmp_path: Path, fs: float, hold: float | None, kind: str, hold_hz: float | None
) -> None:
    df = read_csv(_rec(tmp_path, fs, hold))
    inf = infer_hold(df.segments)
    assert inf.kind == kind
    assert inf.hold_hz == hold_hz  # exact: 7 significant digits of a rate measured from ~1e3 runs
    assert inf.sample_rate_hz == fs
    tm = resolve_timing(df.segments, df.meta)
    # the rows of a held input are its exact ZOH at the logging rate; continuous: no correction
    assert tm.zoh_rate_hz == (fs if hold else None)
    assert tm.latency_s == 0.0 and tm.source["latency_s"] == "default"
    assert tm.warnings == []


def test_quantised_continuous_input_is_not_a_hold(tmp_path: Path) -> None:
    # Δp written with 3 decimals: the slow sines repeat rows near their peaks, irregularly
    segs = read_csv(_rec(tmp_path, 200, None)).segments
    for s in segs:
        np.round(s.dp_alpha_bar, 3, out=s.dp_alpha_bar)
        np.round(s.dp_beta_bar, 3, out=s.dp_beta_bar)
    assert infer_hold(segs).kind in ("continuous", "irregular")
    assert resolve_timing(segs, {}).zoh_rate_hz is None


@pytest.mark.parametrize(
    ("fs", "fh", "rate"),
    [(200, 50, 200), (50, 50, 50), (200, 1000, 1000), (125, 50, 250), (200, None, None),
     (200, 200 / np.pi, None)],
)  # fmt: skip
def test_correction_rate_is_the_lcm(fs: float, fh: float | None, rate: float | None) -> None:
    got = correction_rate(fs, fh)
    assert got == (pytest.approx(rate) if rate is not None else None)


def _with_meta(tmp_path: Path, meta: str, fs: float = 200, hold: float | None = 50) -> Path:
    p = _rec(tmp_path, fs, hold)
    text = p.read_text()
    p.write_text(meta + text)
    return p


def test_metadata_lines_are_parsed(tmp_path: Path) -> None:
    p = _with_meta(tmp_path, "# logged by rig 3\n#input_hold_hz = 50\n# latency_s=0.004\n"
                   "#  sample_rate_hz=200\n# operator=someone\n")  # fmt: skip
    df = read_csv(p)
    assert df.meta == {"input_hold_hz": 50.0, "latency_s": 0.004, "sample_rate_hz": 200.0}
    assert df.meta_lines == {"input_hold_hz": 2, "latency_s": 3, "sample_rate_hz": 4}
    assert df.unknown_keys == ["operator (line 5)"]
    assert df.segments[0].first_line == 7  # header on line 6
    tm = resolve_timing(df.segments, df.meta)
    assert (tm.zoh_rate_hz, tm.latency_s, tm.warnings) == (200.0, 0.004, [])
    assert tm.source == {"input_hold_hz": "stated", "latency_s": "stated",
                         "sample_rate_hz": "stated"}  # fmt: skip
    none = read_csv(_with_meta(tmp_path, "# input_hold_hz=none\n", hold=None))
    assert none.meta == {"input_hold_hz": None}


@pytest.mark.parametrize(
    ("meta", "where", "needle"),
    [("# latency_s=-1\n", ":1:13:", "latency_s must be a number in [0, 1]"),
     ("# input_hold_hz=fast\n", ":1:17:", "input_hold_hz must be a number in (0, 100000] or none"),
     ("# sample_rate_hz=0\n", ":1:", "sample_rate_hz must be a number in (0, 100000]"),
     ("# latency_s=0\n# latency_s=0.1\n", ":2:", "latency_s stated twice"),
     ("# input_hold_hz=50\n\n", ":2:", "missing header")],
)  # fmt: skip
def test_bad_metadata_names_line_key_and_range(
    tmp_path: Path, meta: str, where: str, needle: str
) -> None:
    with pytest.raises(DataFileError) as exc:
        read_csv(_with_meta(tmp_path, meta))
    assert where in str(exc.value) and needle in str(exc.value)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    ("meta", "fs", "hold", "needle", "zoh"),
    [("# input_hold_hz=50\n", 200, None, "input_hold_hz=50 contradicts the data", 200.0),
     ("# input_hold_hz=none\n", 200, 50, "piecewise constant at 50 Hz", None),
     ("# input_hold_hz=20\n", 200, 50, "input_hold_hz=20 contradicts", 200.0),
     ("# sample_rate_hz=100\n", 200, 50, "sample_rate_hz=100 contradicts the time stamps", 100.0)],
)  # fmt: skip
def test_stated_values_that_contradict_the_data_warn(
    tmp_path: Path, meta: str, fs: float, hold: float | None, needle: str, zoh: float | None
) -> None:
    df = read_csv(_with_meta(tmp_path, meta, fs, hold))
    tm = resolve_timing(df.segments, df.meta, name="x.csv")
    assert len(tm.warnings) == 1 and tm.warnings[0].startswith("x.csv: ")
    assert needle in tm.warnings[0]
    assert tm.zoh_rate_hz == zoh  # the stated value is used: the user said so


def test_header_only_file_with_metadata_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "m.csv"
    p.write_text("# latency_s=0\n" + ",".join(HEADER) + "\n")
    with pytest.raises(DataFileError, match=r":3:1: no data rows"):
        read_csv(p)


def test_inferred_hold_is_snapped_within_its_own_resolution(tmp_path: Path) -> None:
    """A 50 Hz hold logged at 125 Hz: the runs (3, 2, 3, 2, ...) of each segment start and end
    within a row of a hold instant, so the rate measured from them is off by ~2e-4 (50.0118 Hz
    here), beyond the 1e-5 of a stated rate but within the inference's resolution
    ``hold_rtol`` (~8e-4): the hold is snapped to f_s · 2/5 = 50 Hz and corrected at
    lcm(125, 50) = 250 Hz (before: no correction, and a false τ of ~1.6 ms)."""
    df = read_csv(Recording(125, 50).write(tmp_path / "r125.csv"))
    inf = infer_hold(df.segments)
    assert inf.kind == "held" and inf.hold_hz is not None and inf.hold_hz != 50.0
    assert abs(inf.hold_hz / 50.0 - 1) < inf.hold_rtol < 1e-3
    assert correction_rate(125.0, inf.hold_hz) is None  # the exact-ratio test alone fails
    tm = resolve_timing(df.segments, df.meta)
    assert tm.input_hold_hz == 50.0 and tm.zoh_rate_hz == 250.0


def test_hold_near_but_not_at_a_ratio_is_not_snapped() -> None:
    """200/π Hz logged at 200 Hz is within 4e-4 of 22/7, but its runs drift: not a lattice."""
    from softarm.sysid.hold import _lattice

    fh, fs = 200 / np.pi, 200.0
    change = np.unique(np.ceil(np.arange(0, 2000) / fh * fs - 1e-9).astype(int))
    runs = [np.diff(change)]
    assert _lattice(runs, fs, fh, 1e-3) is None
    change5 = np.unique(np.ceil(np.arange(0, 2000) / 50.0 * 125.0 - 1e-9).astype(int))
    assert _lattice([np.diff(change5)], 125.0, 50.0068, 1e-3) == 50.0
