"""CSV loader errors (line:column), fuzzing, and write → load → identify round trip."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softarm.model.params import AxisParams
from softarm.sysid import lti
from softarm.sysid.csvdata import HEADER, DataFileError, Segment, load_csv, write_csv
from softarm.sysid.design import SteppedSineSpec
from softarm.sysid.pipeline import identify

M, R0 = 0.2, 0.3
J = M / 4 * R0**2
FS = 100.0
HEAD = ",".join(HEADER)


def _truth(pbar: float) -> AxisParams:
    # Linear in pbar; zeta ~ 0.3 at pbar = 1.5 keeps the records short.
    return AxisParams(eta=0.3 + 0.1 * pbar, T=0.03, d=0.03 + 0.01 * pbar, k=0.4 + 0.6 * pbar)


def _segments(
    levels: tuple[float, ...],
    noise_rad: float,
    seed: int,
    truth: Callable[[float], AxisParams] = _truth,
) -> list[Segment]:
    """Stepped sines on both axes of the plant ``truth(p̄)`` at each level (ZOH at FS)."""
    rng = np.random.default_rng(seed)
    segs: list[Segment] = []
    t0 = 0.0
    for pb in levels:
        p = truth(pb)
        design = SteppedSineSpec(
            fs_hz=FS, f_min_hz=0.4, f_max_hz=10.0, n_freq=9, prior=p, inertia_kg_m2=J,
            target_amp_rad=0.05, dp_amp_max_bar=0.4, dp_amp_min_bar=0.02,
        ).build()  # fmt: skip
        for ax in ("alpha", "beta"):
            for i in range(len(design.segments)):
                t, u = design.segment_input(i)
                y = lti.simulate_zoh(p, J, u, 1 / FS) + noise_rad * rng.standard_normal(t.size)
                z = np.zeros_like(u)
                other = noise_rad * rng.standard_normal(t.size)
                seg = Segment(
                    pb, design.segments[i].freq_hz, ax, t0 + t,
                    u if ax == "alpha" else z, z if ax == "alpha" else u,
                    y if ax == "alpha" else other, other if ax == "alpha" else y,
                )  # fmt: skip
                segs.append(seg)
                t0 += t[-1] + 1.0  # one second of rest between segments
    return segs


def test_round_trip_write_load_identify(tmp_path: Path) -> None:
    segs = _segments((0.5, 1.5, 2.5), noise_rad=2e-4, seed=3)
    path = tmp_path / "data.csv"
    write_csv(path, segs)
    back = load_csv(path)
    assert len(back) == len(segs)
    for a, b in zip(segs, back, strict=True):
        assert (a.pbar_bar, a.freq_hz, a.excited) == (b.pbar_bar, b.freq_hz, b.excited)
        np.testing.assert_array_equal(a.t_s, b.t_s)
        np.testing.assert_array_equal(a.dp_alpha_bar, b.dp_alpha_bar)
        np.testing.assert_allclose(a.alpha_rad, b.alpha_rad, rtol=1e-15, atol=1e-18)
    res = identify(back, M, R0, zoh_rate_hz=FS)
    assert res.model is not None
    for ax in ("alpha", "beta"):
        for pb, fit in res.fits[ax].items():
            true = _truth(pb)
            for n in ("eta", "T", "d", "k"):
                z = (getattr(fit.params, n) - getattr(true, n)) / getattr(fit.std, n)
                # 4 sigma: residual aliasing after the ZOH correction (< 1e-4 relative) is far
                # below the noise, so the fit errors are the estimator noise only.
                assert abs(z) < 4.0, (ax, pb, n, z)
            assert 0.3 < fit.gof < 3.0
        # Held-out stiffness level: the LPV prediction matches the truth within 3 sigma.
        pred, sd = res.model.axis_params(ax, 1.0), res.model.param_std(ax, 1.0)
        for n in ("eta", "T", "d", "k"):
            assert abs(getattr(pred, n) - getattr(_truth(1.0), n)) < 3 * getattr(sd, n), n
    assert res.summary["alpha"]["degrees"]["T"] == 0
    assert res.summary["alpha"]["degrees"]["k"] == 1


def test_irregular_logging_uses_sine_fit(tmp_path: Path) -> None:
    # Resample one segment at jittered times (linear interpolation of a dense ZOH simulation is
    # not needed: evaluate the analytic steady state of a known complex gain at those times).
    rng = np.random.default_rng(5)
    f, g = 2.0, 0.8 * np.exp(-0.6j)
    t = (np.arange(350) + rng.uniform(-0.3, 0.3, 350)) / 87.3  # jittered ~87.3 Hz logger
    u = 0.3 * np.sin(2 * np.pi * f * t)
    y = 0.3 * abs(g) * np.sin(2 * np.pi * f * t + np.angle(g))
    z = np.zeros_like(t)
    seg = Segment(1.0, f, "alpha", t, u, z, y, z)
    path = tmp_path / "irregular.csv"
    write_csv(path, [seg])
    (back,) = load_csv(path)
    from softarm.sysid.pipeline import estimate_segment

    pt = estimate_segment(back, "alpha")
    assert abs(pt.G - g) < 1e-9
    assert pt.n_discarded == 4


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "d.csv"
    p.write_text(text)
    return p


def _rows(n: int = 200, f: float = 1.0, fs: float = 20.0) -> list[str]:
    return [
        f"{k / fs},1.0,{f},{float(np.sin(2 * np.pi * f * k / fs))!r},0,0.1,0" for k in range(n)
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("text", "where", "what"),
    [
        ("", ":1:1:", "missing header"),
        ("time_s,pbar,freq_hz\n", ":1:8:", "expected column 'pbar_bar'"),
        (HEAD + ",extra\n", ":1:69:", "unexpected column"),
        ("time_s, pbar_bar, freq_hz\n", ":1:", "missing column 'dp_alpha_bar'"),
        (HEAD + "\n", ":2:1:", "no data rows"),
        (HEAD + "\n0,1,1,0.5,0,x,0\n", ":2:13:", "non-numeric value 'x' in column alpha_deg"),
        (HEAD + "\n0,1,1,0.5,0,1\n", ":2:14:", "expected 7 fields, got 6"),
        (HEAD + "\n0,1,1,0.5,0,1,0,9\n", ":2:17:", "expected 7 fields, got 8"),
        (HEAD + "\n0, 1, nan, 0.5, 0, 1, 0\n", ":2:7:", "'nan' in column freq_hz"),
        (HEAD + "\n0,1,1,0.5,0,1,0\n0,1,1,0.5,0,1,0\n", ":3:1:", "not increasing"),
        (HEAD + "\n0,1,-1,0.5,0,1,0\n", ":2:5:", "freq_hz must be > 0"),
        (HEAD + "\n" + "\n".join(_rows(40)) + "\n", ":2:1:", "spans 2 periods, need at least 6"),
        (HEAD + "\n0,1,1,0,0,1,0\n0.1,1,1,0,0,1,0\n", ":2:1:", "no excitation"),
    ],
)
def test_loader_errors_name_line_and_column(
    tmp_path: Path, text: str, where: str, what: str
) -> None:
    with pytest.raises(DataFileError) as exc:
        load_csv(_write(tmp_path, text))
    msg = str(exc.value)
    assert where in msg and what in msg, msg


def test_non_utf8_is_reported(tmp_path: Path) -> None:
    p = tmp_path / "bin.csv"
    p.write_bytes(HEAD.encode() + b"\n0,1,\xff\n")
    with pytest.raises(DataFileError, match=r":2:5: file is not valid UTF-8"):
        load_csv(p)


def test_splits_by_axis_change_and_gap(tmp_path: Path) -> None:
    fs, f = 20.0, 1.0
    lines = [HEAD]
    k = 0
    for block in ("alpha", "beta", "gap-alpha"):
        if block == "gap-alpha":
            k += 100  # 5 s gap
        for _ in range(160):
            s = np.sin(2 * np.pi * f * k / fs)
            a, b = (s, 0.0) if block != "beta" else (0.0, s)
            lines.append(f"{k / fs},1.0,{f},{float(a)!r},{float(b)!r},0.1,0.2")
            k += 1
    segs = load_csv(_write(tmp_path, "\n".join(lines) + "\n"))
    assert [s.excited for s in segs] == ["alpha", "beta", "alpha"]
    assert [s.t_s.size for s in segs] == [160, 160, 160]
    assert segs[1].first_line == 162


_garbage_line = st.lists(
    st.one_of(st.text(max_size=6), st.floats(allow_nan=True, allow_infinity=True).map(repr)),
    max_size=9,
).map(",".join)


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.one_of(
        st.binary(max_size=300).map(lambda b: ("bytes", b)),
        st.lists(_garbage_line, max_size=8).map(lambda ls: ("text", "\n".join([HEAD, *ls]))),
        st.text(max_size=300).map(lambda s: ("text", s)),
    )
)
def test_fuzz_garbage_only_raises_data_file_error(tmp_path: Path, case: tuple[str, object]) -> None:
    kind, payload = case
    p = tmp_path / "fuzz.csv"
    if kind == "bytes":
        assert isinstance(payload, bytes)
        p.write_bytes(payload)
    else:
        assert isinstance(payload, str)
        p.write_text(payload, encoding="utf-8", errors="surrogatepass")
    try:
        segs = load_csv(p)
    except DataFileError as exc:
        assert str(exc).startswith(str(p) + ":")
    else:
        assert all(isinstance(s, Segment) for s in segs)


@pytest.mark.parametrize(
    ("meta", "scale", "where", "what"),
    [
        ("", 1e3, ":3:1:", "(0.02 Hz logging): under 2 samples per period at freq_hz=1"),
        ("# sample_rate_hz=20\n", 1e3, ":4:1:", "but # sample_rate_hz=20 (line 1) means 0.05 s"),
        ("# sample_rate_hz=20\n", 1e6, ":4:1:", "the time stamps look like µs"),
    ],
)
def test_time_stamps_in_ms_are_named(
    tmp_path: Path, meta: str, scale: float, where: str, what: str
) -> None:
    # a logger writing ms into time_s: a 20 Hz log reads as one row every 50 s
    rows = [r.split(",", 1) for r in _rows()]
    text = meta + HEAD + "\n" + "\n".join(f"{float(t) * scale!r},{rest}" for t, rest in rows)
    with pytest.raises(DataFileError) as exc:
        load_csv(_write(tmp_path, text + "\n"))
    msg = str(exc.value)
    assert where in msg and what in msg and "time_s" in msg, msg
    if scale == 1e3:
        assert "look like ms (0.05 s steps, 20 Hz): give time_s in seconds" in msg, msg
    # the same rows in seconds load, with or without the stated rate
    text = meta + HEAD + "\n" + "\n".join(_rows()) + "\n"
    assert len(load_csv(_write(tmp_path, text))) == 1


def _coverage_file(tmp_path: Path, levels: tuple[float, ...], freqs: tuple[float, ...]) -> Path:
    """Sines on each axis at each (p̄, f), 7 periods at 20 Hz: enough to pass the loader."""
    fs, t, lines = 20.0, 0.0, [HEAD]
    for pb in levels:
        for f in freqs:
            for ax in ("alpha", "beta"):
                for k in range(int(7 * fs / f)):
                    u = float(np.sin(2 * np.pi * f * k / fs))
                    dp = f"{u!r},0" if ax == "alpha" else f"0,{u!r}"
                    lines.append(f"{t!r},{pb},{f},{dp},0.1,0.1")
                    t = round(t + 1 / fs, 9)
    path = tmp_path / "cov.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    ("levels", "freqs", "needles"),
    [
        (
            (1.0,),
            (0.5, 1.0, 2.0, 4.0),
            ["at least 2 p̄ levels (pbar_bar) for each axis", "has 1 for alpha (1 bar) and 1 for"],
        ),
        (
            (1.0, 1.2),
            (0.5, 1.0, 2.0),
            [
                "transport delay needs at least 4 distinct frequencies (freq_hz)",
                "has 3 (0.5, 1, 2 Hz)",
                "experiments.identification.transport_delay_s",
            ],
        ),
    ],
)
def test_data_coverage_is_checked_before_the_fit(
    tmp_path: Path,
    levels: tuple[float, ...],
    freqs: tuple[float, ...],
    needles: list[str],
) -> None:
    from typer.testing import CliRunner

    from softarm.cli import app

    path = _coverage_file(tmp_path, levels, freqs)
    r = CliRunner().invoke(app, ["identify", "--data", str(path), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and "identification failed" not in r.output, r.output
    assert str(path) in r.output.replace("\n", ""), r.output
    for needle in needles:
        assert needle in r.output.replace("\n", ""), (needle, r.output)
