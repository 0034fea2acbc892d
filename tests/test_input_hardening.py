"""Issue #10 items 6, 7, 10: each class of nonsense input is refused in one line (each test here
failed on the code before the change: a traceback, a silent misreading, or a nonsense model)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from softarm.config import ConfigError
from softarm.control.trajectories import TrajectoryError
from softarm.control.waypoints import load_trajectory
from softarm.model.lpv import AxisModel, LPVModel, ModelFileError, ParamPolynomial
from softarm.model.params import AxisParams
from softarm.model.plausibility import ImplausibleModelError, check_model
from softarm.simconfig import load_config
from softarm.sysid.csvdata import HEADER, DataFileError, load_csv, write_csv
from softarm.sysid.pipeline import ImplausibleDataError, identify
from softarm.sysid.plots import bode_figure, params_figure
from tests.sysid.test_sysid_csv_pipeline import FS, R0, M, _segments

HEAD = ",".join(HEADER)


def _one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert msg and "\n" not in msg, msg
    return msg


# --- config and --set ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("control:\n  crossover_rad_s: 1_0\n", "'1_0' is not a number in YAML 1.2"),
        ("control:\n  crossover_rad_s: 1:30\n", "reads it as 90"),
        ("control:\n  crossover_rad_s: 5\n  crossover_rad_s: 6\n", "duplicate key"),
        ("a:\n" + "".join("  " * (i + 1) + "- \n" for i in range(500)), "nested deeper than 32"),
        ("[" * 500 + "]" * 500, "nested deeper than 32"),
        ("a: &a [*a]\n", "recursive structure"),
    ],
)
def test_config_file_nonsense_is_one_line(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    msg = _one_line(exc.value)
    assert needle in msg and str(p) in msg, msg


def test_config_bom_and_non_utf8(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_bytes(b"\xef\xbb\xbfcontrol:\n  crossover_rad_s: 12\n")
    assert load_config(p).control.crossover_rad_s == 12
    p.write_bytes(b"control:\n  crossover_rad_s: \xff\n")
    with pytest.raises(ConfigError, match="byte offset 28"):
        load_config(p)


def test_set_1_0_is_not_ten() -> None:
    with pytest.raises(ConfigError, match=r"--set control.crossover_rad_s: .*'1_0'") as exc:
        load_config(overrides=["control.crossover_rad_s=1_0"])
    _one_line(exc.value)
    assert load_config(overrides=["control.crossover_rad_s=1e1"]).control.crossover_rad_s == 10


# --- model files ---------------------------------------------------------------------------
def _model(k: tuple[float, ...] = (-1.0, 10.0), eta: float = 8.0, d: float = 0.13) -> LPVModel:
    ax = AxisModel(eta=ParamPolynomial((eta,)), T=ParamPolynomial((0.003,)),
                   d=ParamPolynomial((d,)), k=ParamPolynomial(k))  # fmt: skip
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)


def test_plausible_model_loads(tmp_path: Path) -> None:
    _model().save(tmp_path / "m.json")
    LPVModel.load(tmp_path / "m.json")


@pytest.mark.parametrize(
    ("model", "needle"),
    [
        (_model(k=(11.0, -10.0)), "axes.alpha.k = 0 N*m/rad at pbar = 1.1 bar"),  # root
        (_model(k=(1e-9,), eta=1e9), "axes.alpha.eta = 1e+09"),
        (_model(k=(1e-9,), eta=1e-9), "resonance"),
        (_model(d=-0.1), "axes.alpha.d"),
        (_model(d=50.0), "damping ratio"),
    ],
)
def test_implausible_model_file_is_refused(tmp_path: Path, model: LPVModel, needle: str) -> None:
    p = tmp_path / "m.json"
    model.save(p)
    with pytest.raises(ImplausibleModelError) as exc:
        LPVModel.load(p)
    msg = _one_line(exc.value)
    assert isinstance(exc.value, ModelFileError)  # what every CLI already catches
    assert needle in msg and "allowed range" in msg and str(p) in msg, msg


def test_k_negative_between_grid_points_is_caught() -> None:
    # k dips below 0 only in a 2e-6 bar window around 1.1 bar (between the 1 mbar grid points).
    c = 1e6
    model = _model(k=(c * 1.1**2 - 1e-6, -2 * c * 1.1, c))
    with pytest.raises(ImplausibleModelError, match=r"axes\.alpha\.k = "):
        check_model(model)


@pytest.mark.parametrize(
    "text",
    ["[" * 100_000 + "]" * 100_000, '{"format": 1, "format": 2}', '{"a": NaN}', '{"a": 1e999}'],
)
def test_model_json_nonsense_is_one_line(tmp_path: Path, text: str) -> None:
    p = tmp_path / "m.json"
    p.write_text(text)
    with pytest.raises(ModelFileError) as exc:
        LPVModel.load(p)
    assert str(p) in _one_line(exc.value)


# --- waypoint files ------------------------------------------------------------------------
WP = "waypoints:\n  - {alpha_deg: 0, beta_deg: 0, pbar_bar: 1.1}\n  - {alpha_deg: %s, beta_deg: 0, pbar_bar: 1.1, duration_s: 1}\n"  # noqa: E501


@pytest.mark.parametrize(
    ("suffix", "content", "needle"),
    [
        (".yaml", b"waypoints:\n  - {alpha_deg: \xe9}\n", "byte offset 27"),
        (
            ".yaml",
            (WP % "0").replace("beta_deg: 0,", "beta_deg: 0, beta_deg: 1,", 1).encode(),
            "dup",
        ),
        (".json", ("[" * 100_000).encode(), "nested deeper"),
        (".yaml", (WP % ".nan").encode(), "waypoint 1: alpha_deg must be a finite number"),
        (".yaml", (WP % ".inf").encode(), "waypoint 1: alpha_deg must be a finite number"),
        (".yaml", (WP % "1e308").encode(), "waypoint 1: alpha_deg = 1e+308 outside"),
        (".json", b'{"waypoints": [{"alpha_deg": NaN}]}', "NaN is not a JSON number"),
        (".json", b'{"waypoints": [{"alpha_deg": 1e400}]}', "overflows"),
    ],
)
def test_waypoint_file_nonsense_is_one_line(
    tmp_path: Path, suffix: str, content: bytes, needle: str
) -> None:
    p = tmp_path / f"wp{suffix}"
    p.write_bytes(content)
    with pytest.raises(TrajectoryError) as exc:
        load_trajectory(p)
    msg = _one_line(exc.value)
    assert needle in msg and str(p) in msg, msg


# --- recorded data -------------------------------------------------------------------------
def _rows(n: int = 200, f: float = 1.0, fs: float = 20.0, pbar: str = "1.0") -> list[str]:
    return [f"{k / fs},{pbar},{f},{float(np.sin(2 * np.pi * f * k / fs))!r},0,0.1,0"
            for k in range(n)]  # fmt: skip


def _csv(tmp_path: Path, rows: list[str], prefix: bytes = b"") -> Path:
    p = tmp_path / "d.csv"
    p.write_bytes(prefix + (HEAD + "\n" + "\n".join(rows) + "\n").encode())
    return p


@pytest.mark.parametrize(
    ("col", "value", "needle"),
    [
        (5, "1e300", "alpha_deg 1e+300 outside the allowed range [-180, 180] deg"),
        (3, "1e308", "dp_alpha_bar 1e+308 outside the allowed range [-10, 10] bar"),
        (0, "1e300", "time_s"),
        (2, "1e300", "freq_hz"),
    ],
)
def test_csv_huge_values_name_the_range(tmp_path: Path, col: int, value: str, needle: str) -> None:
    rows = _rows()
    cells = rows[-1].split(",")
    cells[col] = value
    rows[-1] = ",".join(cells)
    with pytest.raises(DataFileError) as exc:
        load_csv(_csv(tmp_path, rows))
    msg = _one_line(exc.value)
    assert f"d.csv:201:{len(','.join(cells[:col])) + (2 if col else 1)}:" in msg
    assert needle in msg, msg


def test_csv_excel_bom_header_is_accepted(tmp_path: Path) -> None:
    segs = load_csv(_csv(tmp_path, _rows(), prefix=b"\xef\xbb\xbf"))
    assert len(segs) == 1 and segs[0].t_s.size == 200


def test_csv_pbar_in_mbar_is_named(tmp_path: Path) -> None:
    p = _csv(tmp_path, _rows(pbar="1000"))
    with pytest.raises(DataFileError, match=r"d.csv:2:\d+: pbar_bar 1000 outside .*\[0, 10\] bar"
                       r".*looks like mbar"):  # fmt: skip
        load_csv(p)
    with pytest.raises(DataFileError, match=r"\[1, 1.2\] bar \(arm.pbar_range_bar\).*mbar"):
        load_csv(p, pbar_range_bar=(1.0, 1.2))


def test_csv_noisy_pbar_is_explained(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rows = [r.replace(",1.0,", f",{1.0 + 0.002 * rng.standard_normal():.5f},", 1) for r in _rows()]
    with pytest.raises(DataFileError) as exc:
        load_csv(_csv(tmp_path, rows))
    msg = _one_line(exc.value)
    assert "pbar_bar varies within the segment" in msg and "measured, noisy pressure" in msg
    assert "one constant value per segment" in msg and "std 0.0019 bar" in msg, msg


def test_sign_inverted_dp_column_is_refused(tmp_path: Path) -> None:
    segs = _segments((0.5, 1.5, 2.5), noise_rad=2e-4, seed=3)
    inv = [dataclasses.replace(s, dp_beta_bar=-s.dp_beta_bar) for s in segs]
    write_csv(tmp_path / "inv.csv", inv)
    with pytest.raises(ImplausibleDataError) as exc:
        identify(load_csv(tmp_path / "inv.csv"), M, R0, zoh_rate_hz=FS)
    msg = _one_line(exc.value)
    assert "dp_beta_bar: the sign looks inverted" in msg and "flip the sign of dp_beta_bar" in msg


def test_identification_gate_rejects_and_keeps_the_model() -> None:
    # DC gain η/k = 300 rad/bar: 13 mbar would sweep the whole joint range (module docstring).
    def truth(pb: float) -> AxisParams:
        return AxisParams(eta=300.0, T=0.03, d=0.03 + 0.01 * pb, k=0.4 + 0.6 * pb)

    segs = _segments((0.5, 1.5, 2.5), noise_rad=2e-4, seed=3, truth=truth)
    with pytest.raises(ImplausibleModelError) as exc:
        identify(segs, M, R0, zoh_rate_hz=FS)
    assert "DC gain eta/k" in _one_line(exc.value) and "[0.001, 100]" in str(exc.value)
    assert exc.value.model is not None  # for model_rejected.json
    res = identify(segs, M, R0, zoh_rate_hz=FS, check=False)
    assert res.model is not None


# --- plots ---------------------------------------------------------------------------------
def test_plots_skip_non_finite_traces(tmp_path: Path) -> None:
    import io

    segs = _segments((0.5, 1.5), noise_rad=2e-4, seed=3)
    res = identify(segs, M, R0, zoh_rate_hz=FS)
    pts = res.points["alpha"][0.5]
    pts[0] = dataclasses.replace(pts[0], G=complex(np.nan, 0.0))
    fit = res.fits["alpha"][1.5]
    res.fits["alpha"][1.5] = dataclasses.replace(
        fit, params=AxisParams(np.inf, fit.params.T, fit.params.d, fit.params.k)
    )
    for fig in (bode_figure(res, "alpha"), params_figure(res, "alpha")):
        fig.savefig(io.BytesIO(), format="png")  # raised "Axis limits cannot be NaN or Inf"
        texts = [t.get_text() for a in fig.axes for t in a.texts]
        assert any("not drawn (non-finite values)" in t for t in texts), texts
    json.dumps(res.summary, default=str)


def test_rejected_model_carries_the_delay_and_the_message_names_it() -> None:
    """The gate sees the model with its transport delay: ``model_rejected.json`` holds the τ
    the fits were made with, and the one-line message names it."""

    def truth(pb: float) -> AxisParams:
        return AxisParams(eta=300.0, T=0.03, d=0.03 + 0.01 * pb, k=0.4 + 0.6 * pb)

    segs = _segments((0.5, 1.5, 2.5), noise_rad=2e-4, seed=3, truth=truth)
    with pytest.raises(ImplausibleModelError) as exc:
        identify(segs, M, R0, zoh_rate_hz=FS, transport_delay_s=0.05)
    assert exc.value.model is not None and exc.value.model.transport_delay_s == 0.05
    msg = _one_line(exc.value)
    assert "DC gain eta/k" in msg and "transport delay τ = 0.05 ± 0 s, stated" in msg, msg
