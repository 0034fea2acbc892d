"""Acceptance of ``softarm identify --data`` on recordings of an independent generator.

The generator (:mod:`tests.sysid.recorded_arm`) simulates the paper's structure exactly in
continuous time, logged at 100 or 200 Hz, with or without a 50 Hz input hold, with sensor noise and
k(p̄) linear; the files carry **no timing keys**. The model must match the truth within 2 % in
magnitude and 1° in phase over 0.3–6 Hz at p̄ = 1.07 bar, which no level measured (issue #12).
Measured (seed 0): at most 0.3 % and 0.12° (``docs/identification.md``): the bound is the issue's,
a wrong ZOH assumption costs 4–18° at 6 Hz.

The quality gate on three recordings of the same arm: exact (ok), with a ±25 % gain ripple from
frequency to frequency that the structure cannot follow (ε = 0.254: warn) and with ±45 %
(ε = 0.447: fail); the thresholds are 0.15 and 0.35 (:mod:`softarm.sysid.quality`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from tests.sysid.recorded_arm import Recording, Truth
from typer.testing import CliRunner

from softarm.cli import app
from softarm.model.lpv import LPVModel

runner = CliRunner()
FREQS = np.geomspace(0.3, 6.0, 40)
HOLDOUT_BAR = 1.07


def _identify(data: Path, out: Path, *args: str) -> tuple[int, str, Path]:
    r = runner.invoke(app, ["identify", "--data", str(data), "--out", str(out), *args])
    return r.exit_code, r.output, out


def _frf_errors(model: LPVModel) -> tuple[float, float]:
    mag, ph = 0.0, 0.0
    for ax in ("alpha", "beta"):
        ratio = model.frf(ax, FREQS, HOLDOUT_BAR) / Truth().frf(ax, HOLDOUT_BAR, FREQS)
        mag = max(mag, float(np.max(np.abs(np.abs(ratio) - 1.0))))
        ph = max(ph, float(np.max(np.abs(np.degrees(np.angle(ratio))))))
    return mag, ph


@pytest.mark.parametrize(
    ("fs", "hold"),
    [(200, 50), pytest.param(100, None, marks=pytest.mark.slow),
     pytest.param(200, None, marks=pytest.mark.slow),
     pytest.param(100, 50, marks=pytest.mark.slow)],
)  # fmt: skip
def test_recorded_data_without_timing_keys_give_the_truth(
    tmp_path: Path, fs: float, hold: float | None
) -> None:
    data = Recording(fs, hold).write(tmp_path / "rec.csv")
    assert not data.read_text(encoding="utf-8").startswith("#")
    code, output, out = _identify(data, tmp_path / "run")
    assert code == 0, output
    mag, ph = _frf_errors(LPVModel.load(out / "model.json"))
    assert mag < 0.02 and ph < 1.0, (mag, ph)
    m = json.loads((out / "metrics.json").read_text())
    (tm,) = m["timing"]["files"]
    assert tm["inferred"]["kind"] == ("held" if hold else "continuous")
    assert tm["zoh_rate_hz"] == (fs if hold else None) and tm["latency_s"] == 0.0
    assert m["quality"]["verdict"] == "ok", m["quality"]


GATE_FREQS = tuple(np.geomspace(0.5, 10.0, 9))


def _gate_recording(path: Path, ripple: float) -> Path:
    def extra(axis: str, f: float, t: npt.NDArray[np.float64], y: npt.NDArray[np.float64]):  # type: ignore[no-untyped-def]
        # the lowest frequency is left exact: the plausibility gate's check of the low-frequency
        # gain (within a factor 2) would otherwise refuse the worst case before the quality gate
        i = int(np.argmin(np.abs(np.array(GATE_FREQS) - f)))
        return y * (1.0 + ripple * (-1) ** i * (i > 0))

    rec = Recording(100, 50, levels_bar=(1.0, 1.1, 1.2), freqs_hz=GATE_FREQS, n_periods=8,
                    extra=extra)  # fmt: skip
    return rec.write(path)


@pytest.fixture(scope="module")
def gate_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("gate")
    return {v: _gate_recording(d / f"{v}.csv", r)
            for v, r in (("ok", 0.0), ("warn", 0.25), ("fail", 0.45))}  # fmt: skip


def test_gate_passes_warns_and_fails(gate_files: dict[str, Path], tmp_path: Path) -> None:
    for verdict in ("ok", "warn"):
        code, output, out = _identify(gate_files[verdict], tmp_path / verdict)
        assert code == 0, output
        q = json.loads((out / "metrics.json").read_text())["quality"]
        assert q["verdict"] == verdict, q
        assert f"(quality: {verdict})" in output
        if verdict == "warn":
            assert any("model-error floor" in r for r in q["reasons"])
            assert "warning: identification quality (warn): alpha: model-error floor" in output
        else:
            assert q["reasons"] == [] and "warning" not in output
    code, output, out = _identify(gate_files["fail"], tmp_path / "fail")
    assert code == 2
    line = output.strip().splitlines()[-1]
    assert line.startswith("error: identification quality: fail: alpha: model-error floor 0.4")
    assert ">= 0.35" in line and "--accept-poor-fit" in line
    assert (out / "model_rejected.json").is_file() and not (out / "model.json").exists()


def test_accept_poor_fit_keeps_the_model(gate_files: dict[str, Path], tmp_path: Path) -> None:
    code, output, out = _identify(gate_files["fail"], tmp_path / "run", "--accept-poor-fit")
    assert code == 0, output
    q = json.loads((out / "metrics.json").read_text())["quality"]
    assert q["verdict"] == "fail" and q["accepted_poor_fit"] is True
    assert "warning: identification quality (fail)" in output
    LPVModel.load(out / "model.json")


def test_contradicting_timing_key_warns_in_output_and_metrics(
    gate_files: dict[str, Path], tmp_path: Path
) -> None:
    p = tmp_path / "stated.csv"
    p.write_text("# input_hold_hz=none\n" + gate_files["ok"].read_text(encoding="utf-8"))
    code, output, out = _identify(p, tmp_path / "run")
    assert code == 0, output
    m = json.loads((out / "metrics.json").read_text())
    assert m["quality"]["verdict"] == "warn"
    (w,) = m["timing"]["warnings"]
    assert "input_hold_hz=none contradicts the data" in w and w in m["quality"]["reasons"]
    assert "contradicts the data" in output


def test_fixed_and_prior_T(gate_files: dict[str, Path], tmp_path: Path) -> None:
    truth_T = Truth().T
    code, output, out = _identify(gate_files["ok"], tmp_path / "fixed", "--set",
                                  "experiments.identification.T_fixed_s=0.025")  # fmt: skip
    assert code == 0, output
    model = LPVModel.load(out / "model.json")
    for ax in ("alpha", "beta"):
        assert model.axis_params(ax, 1.1).T == pytest.approx(0.025, rel=1e-12)  # type: ignore[arg-type]
    code, output, out = _identify(gate_files["ok"], tmp_path / "prior", "--set",
                                  "experiments.identification.T_prior_s=0.025")  # fmt: skip
    assert code == 0, output
    model = LPVModel.load(out / "model.json")
    # exact data determine T to < 1 %: a 50 % prior moves it by far less than the gap to 0.025
    assert model.axis_params("alpha", 1.1).T == pytest.approx(truth_T, rel=0.02)
