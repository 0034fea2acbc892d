"""`softarm identify --data` and `softarm model frf`: files, exit codes, JSON output, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm.cli import app
from softarm.experiments import stepped_sine as ss
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.model.params import AXES
from softarm.pipeline.identify import twin_meta
from softarm.simconfig import load_config
from softarm.sysid.csvdata import write_csv
from softarm.sysid.pipeline import identify
from tests.test_identify_experiment import FAST, LevelFake

runner = CliRunner()


@pytest.fixture(scope="module")
def data_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, LPVModel, ss.Recording]:
    cfg = load_config(overrides=FAST)
    ident = cfg.experiments.identification
    rec = ss.run_stepped_sine(
        LevelFake(seed=2), ident, cfg.arm, cfg.safety, ss.pbar_levels(ident, cfg.arm)
    )
    path = tmp_path_factory.mktemp("data") / "rec.csv"
    # the timing lines the twin's export writes: 50 Hz hold logged at 50 Hz, no latency (FAST)
    write_csv(path, rec.segments, meta=twin_meta(cfg))
    kw = ss.estimate_kwargs(ident, cfg.timing.outer_rate_hz)
    res = identify(rec.segments, cfg.arm.link_mass_kg, cfg.arm.radius_m, **kw)
    assert res.model is not None
    return path, res.model, rec


def _sets() -> list[str]:
    return [a for s in FAST for a in ("--set", s)]


def test_identify_from_data_writes_model_metrics_figures(
    data_file: tuple[Path, LPVModel, ss.Recording], tmp_path: Path
) -> None:
    path, expected, _ = data_file
    out = tmp_path / "run"
    r = runner.invoke(app, ["identify", "--data", str(path), "--out", str(out), *_sets()])
    assert r.exit_code == 0, r.output
    for name in (
        "model.json",
        "metrics.json",
        "config.yaml",
        "figures/bode_alpha.png",
        "figures/bode_beta.png",
        "figures/params_alpha.png",
        "figures/params_beta.png",
    ):
        assert (out / name).is_file(), name
    assert not (out / "figures" / "holdout.png").exists()  # no twin, no hold-out
    model = LPVModel.load(out / "model.json")
    for ax in AXES:
        for pb in np.linspace(1.0, 1.2, 5):
            # the fit converges to ~1e-12; 1e-8 leaves room for the optimiser's path after
            # last-digit differences of the decimal round trip
            got, want = model.axis_params(ax, pb), expected.axis_params(ax, pb)
            for n in ("eta", "T", "d", "k"):
                assert getattr(got, n) == pytest.approx(getattr(want, n), rel=1e-8), (ax, pb, n)
    m = json.loads((out / "metrics.json").read_text())
    assert m["source"]["kind"] == "data"
    for ax in AXES:
        a = m["axes"][ax]
        assert a["resonance_increasing"] is True  # k rises with p̄ in the known arm
        assert a["k_linear_r2"] > 0.99  # k is exactly linear in the known arm
        assert len(a["levels"]) == 3 and "std" in a["levels"][0]
    assert m["identification_seconds"] > 0
    # the same run directory is refused without --force
    r2 = runner.invoke(app, ["identify", "--data", str(path), "--out", str(out), *_sets()])
    assert r2.exit_code == 2


@pytest.mark.parametrize(
    ("content", "where"),
    [
        ("time_s,pbar_bar,freq_hz,dp_alpha_bar,dp_beta_bar,alpha_deg\n", ":1:"),
        (
            "time_s,pbar_bar,freq_hz,dp_alpha_bar,dp_beta_bar,alpha_deg,beta_deg\n0,1,1,x,0,0,0\n",
            ":2:",
        ),
    ],
)
def test_bad_data_file_exit_2_with_location(content: str, where: str, tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    r = runner.invoke(app, ["identify", "--data", str(bad), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert f"bad.csv{where}" in r.output and "Traceback" not in r.output


def test_single_axis_data_is_a_user_error(
    data_file: tuple[Path, LPVModel, ss.Recording], tmp_path: Path
) -> None:
    rec = data_file[2]
    only_alpha = tmp_path / "alpha.csv"
    write_csv(only_alpha, [s for s in rec.segments if s.excited == "alpha"])
    r = runner.invoke(
        app, ["identify", "--data", str(only_alpha), "--out", str(tmp_path / "o"), *_sets()]
    )
    assert r.exit_code == 2 and "both axes" in r.output and "Traceback" not in r.output


def _model(tmp_path: Path) -> Path:
    def poly(*c: float) -> ParamPolynomial:
        return ParamPolynomial(tuple(c))

    ax = AxisModel(eta=poly(8.0, 2.0), T=poly(0.01), d=poly(0.1), k=poly(1.0, 9.0))
    m = LPVModel(
        0.2, 0.3479, (1.0, 1.2), ax, AxisModel(poly(9.0), poly(0.012), poly(0.11), poly(2.0, 8.0))
    )
    path = tmp_path / "model.json"
    m.save(path)
    return path


@pytest.mark.parametrize(("axis", "mass"), [("alpha", 0.0), ("beta", 0.2)])
def test_model_frf_json_matches_the_model(axis: str, mass: float, tmp_path: Path) -> None:
    path = _model(tmp_path)
    freqs = [0.1, 1.0, 6.5, 20.0, 100.0]
    r = runner.invoke(
        app,
        [
            "model",
            "frf",
            str(path),
            "--axis",
            axis,
            "--pbar",
            "1.1",
            "--mass",
            str(mass),
            "--freq-hz",
            ",".join(map(str, freqs)),
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert doc["freq_hz"] == freqs
    g = LPVModel.load(path).frf(axis, freqs, 1.1, mass)  # type: ignore[arg-type]
    np.testing.assert_allclose(doc["mag"], np.abs(g), rtol=1e-12)
    ph = np.array(doc["phase_deg"])
    # same angle as the model (mod 360), continuous from 0 at DC to -270 at high frequency
    np.testing.assert_allclose(np.exp(1j * np.radians(ph)), g / np.abs(g), atol=1e-12)
    assert ph[0] > -10 and -270 < ph[-1] < -240 and np.all(np.diff(ph) < 0)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--pbar", "1.5"], "--pbar"),
        (["--mass", "-1"], "--mass"),
        (["--axis", "gamma"], "--axis"),
        (["--freq-hz", "1,abc"], "--freq-hz"),
        (["--freq-hz", "1,0"], "--freq-hz"),
        (["--freq-hz", "nan"], "--freq-hz"),
    ],
)
def test_model_frf_bad_values_exit_2(args: list[str], needle: str, tmp_path: Path) -> None:
    path = _model(tmp_path)
    r = runner.invoke(app, ["model", "frf", str(path), "--json", *args])
    assert r.exit_code == 2, r.output
    assert needle in r.output and "Traceback" not in r.output
    if needle == "--pbar":
        assert "[1.0, 1.2]" in r.output  # names the model's range


def test_model_frf_bad_model_file_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "m.json"
    bad.write_text("{not json")
    r = runner.invoke(app, ["model", "frf", str(bad), "--json"])
    assert r.exit_code == 2 and "m.json:1:" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["model", "frf", str(tmp_path / "missing.json"), "--json"])
    assert r.exit_code == 2 and "Traceback" not in r.output
