"""MCAP logs beside the HDF5 signals: channels, messages and values read back with mcap's reader
equal the HDF5 file; the file is in the run's ledger; ``--mcap`` on the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("mcap", reason="the mcap extra is not installed (pip install softarm[mcap])")

from mcap.reader import make_reader

from softarm import logs_mcap
from softarm.cli import app
from softarm.results import load_signals, save_signals
from softarm.runner import RunLog
from softarm.store import open_run
from tests.test_track_cli import _model


def _log(n: int = 57, t0: float = 0.0) -> RunLog:
    rng = np.random.default_rng(3)
    alpha = rng.normal(size=n)
    alpha[[3, 10]] = np.nan  # dropouts
    return RunLog(
        time_s=t0 + np.arange(n) / 50.0,
        measured={
            "alpha_rad": alpha,
            "p_bar": rng.uniform(0.8, 1.4, size=(n, 3)),
            "valid": np.isfinite(alpha),
            "frame": np.arange(n, dtype=np.int64) * 4,
        },
        command={"p_sp_bar": rng.uniform(0.8, 1.4, size=(n, 3))},
        info={"ref_alpha_rad": np.linspace(-0.5, 0.5, n)},
    )


def _same(a: np.ndarray, b: np.ndarray) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    if np.issubdtype(b.dtype, np.floating):
        np.testing.assert_array_equal(a.astype(float), b)  # NaN == NaN here, else bit-exact
    else:
        assert (a == b).all()


def _check_against_h5(mcap_path: Path, h5_path: Path) -> int:
    """Every non-empty HDF5 group is one channel; its values equal the HDF5 signals."""
    ref = load_signals(h5_path)
    back = logs_mcap.read_mcap(mcap_path)
    groups = [g for g in logs_mcap.GROUPS if getattr(ref, g)]
    with open(mcap_path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.channel_count == len(groups)
    assert summary.statistics.message_count == len(groups) * ref.time_s.size
    enc = {s.encoding for s in summary.schemas.values()}
    assert enc == {"jsonschema"}
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}
    for g in groups:
        data = getattr(ref, g)
        assert set(back[g]) == {"time_s", *data}
        _same(back[g]["time_s"], ref.time_s)
        for name, arr in data.items():
            _same(back[g][name], arr)
        offset = int(back["metadata"]["softarm.signals"]["time_offset_ns"])
        np.testing.assert_array_equal(
            back["log_time_ns"][g], np.round(ref.time_s * 1e9).astype(np.int64) + offset
        )
    return len(groups)


@pytest.mark.parametrize("t0", [0.0, -1.0])
def test_mcap_equals_the_hdf5_signals(tmp_path: Path, t0: float) -> None:
    """Round trip through both files (NaN, booleans, integers, vectors; a time axis that starts
    below zero gets a stated offset, as MCAP times are unsigned)."""
    with open_run(tmp_path / "run") as st:
        logs_mcap.enable(st.dir)
        save_signals(st.dir / "signals.h5", _log(t0=t0), {"trial": 3})
    assert not logs_mcap.wanted(tmp_path / "run" / "signals.h5")  # only while the run is open
    assert _check_against_h5(tmp_path / "run" / "signals.mcap", tmp_path / "run" / "signals.h5")
    back = logs_mcap.read_mcap(tmp_path / "run" / "signals.mcap")
    assert back["metadata"]["softarm.signals"]["trial"] == "3"
    assert (int(back["metadata"]["softarm.signals"]["time_offset_ns"]) > 0) == (t0 < 0)


def test_schema_types_follow_the_signals() -> None:
    s = logs_mcap.group_schema("measured", _log().measured)
    p = s["properties"]
    assert p["valid"] == {"type": "boolean"} and p["frame"] == {"type": "integer"}
    assert p["alpha_rad"]["type"] == ["number", "null"]
    assert p["p_bar"]["type"] == "array" and p["p_bar"]["minItems"] == 3
    json.dumps(s)  # serialisable


def test_no_mcap_unless_enabled(tmp_path: Path) -> None:
    with open_run(tmp_path / "run") as st:
        save_signals(st.dir / "signals.h5", _log())
    assert (tmp_path / "run" / "signals.h5").is_file()
    assert not (tmp_path / "run" / "signals.mcap").exists()


def test_track_with_mcap_writes_it_and_force_deletes_it(tmp_path: Path) -> None:
    """``--mcap`` on a command: an MCAP beside every HDF5 file, equal to it; the files are in
    the run's ledger, so a ``--force`` rerun without ``--mcap`` removes them."""
    model = _model(tmp_path / "m.json")
    out = tmp_path / "run"
    args = ["track", "--trajectory", "return", "--model", str(model), "--no-closed-loop-sine"]
    res = CliRunner().invoke(app, [*args, "--out", str(out), "--mcap"])
    assert res.exit_code == 0, res.output
    h5 = sorted(out.rglob("*.h5"))
    assert h5
    for f in h5:
        assert _check_against_h5(f.with_suffix(".mcap"), f) >= 2
    res = CliRunner().invoke(app, [*args, "--out", str(out), "--force"])
    assert res.exit_code == 0, res.output
    assert sorted(out.rglob("*.h5")) and not sorted(out.rglob("*.mcap"))


def test_mcap_without_the_package_exits_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Asked for but not installed: one line naming the extra, exit 2, no run directory."""
    monkeypatch.setattr(logs_mcap, "available", lambda: False)
    model = _model(tmp_path / "m.json")
    out = tmp_path / "run"
    res = CliRunner().invoke(
        app, ["track", "--model", str(model), "--out", str(out), "--mcap", "--no-closed-loop-sine"]
    )
    assert res.exit_code == 2 and "softarm[mcap]" in res.output
    assert "Traceback" not in res.output and not out.exists()
