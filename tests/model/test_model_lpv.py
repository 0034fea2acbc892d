"""LPVModel: evaluation, python-control export, exact ZOH, JSON round trip and bad files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import cont2discrete

import control
from softarm.model.lpv import AxisModel, LPVModel, ModelFileError, ParamPolynomial


def _model() -> LPVModel:
    def poly(*c: float) -> ParamPolynomial:
        n = len(c)
        return ParamPolynomial(c, tuple(tuple(1e-6 * (i == j) for j in range(n)) for i in range(n)))

    a = AxisModel(eta=poly(0.3, 0.1), T=poly(0.04), d=poly(0.01, 0.004, 0.002), k=poly(0.2, 0.8))
    b = AxisModel(eta=poly(0.35, 0.1), T=poly(0.05), d=poly(0.012, 0.003), k=poly(0.25, 0.7))
    return LPVModel(0.2, 0.3, (0.5, 2.5), a, b, metadata={"source": "unit test"})


def test_axis_params_and_range_check() -> None:
    m = _model()
    p = m.axis_params("alpha", 1.5)
    assert p.eta == pytest.approx(0.45) and p.k == pytest.approx(1.4)
    assert p.d == pytest.approx(0.01 + 0.006 + 0.0045)
    with pytest.raises(ValueError, match=r"pbar_range_bar = \[0.5, 2.5\]"):
        m.axis_params("alpha", 3.0)
    assert m.axis_params("alpha", 3.0, extrapolate=True).k == pytest.approx(2.6)
    with pytest.raises(ValueError, match="axis"):
        m.axis_params("gamma", 1.0)  # type: ignore[arg-type]
    sd = m.param_std("alpha", 1.0)
    assert sd.k == pytest.approx(1e-3 * np.sqrt(2.0))


def test_G_tf_ss_and_zoh_agree() -> None:
    m = _model()
    f = np.array([0.3, 2.0, 9.0])
    g = m.frf("beta", f, 1.2, mass_kg=0.1)
    p = m.axis_params("beta", 1.2)
    j = (0.1 + 0.2 / 4) * 0.3**2
    assert m.inertia(0.1) == pytest.approx(j)
    s = 2j * np.pi * f
    np.testing.assert_allclose(g, p.eta / ((p.T * s + 1) * (j * s**2 + p.d * s + p.k)), rtol=1e-13)
    tf = m.to_transfer_function("beta", 1.2, 0.1)
    ss = m.to_state_space("beta", 1.2, 0.1)
    for sys in (tf, ss):
        np.testing.assert_allclose([complex(sys(sk)) for sk in s], g, rtol=1e-10)
    dt = 0.02
    sysd = m.discretize("beta", 1.2, 0.1, dt)
    ad, bd, *_ = cont2discrete((ss.A, ss.B, ss.C, ss.D), dt, method="zoh")
    np.testing.assert_allclose(sysd.A, ad, atol=1e-12)
    np.testing.assert_allclose(sysd.B, bd, atol=1e-12)
    assert sysd.dt == dt
    ref = control.sample_system(ss, dt, method="zoh")
    np.testing.assert_allclose(sysd.A, ref.A, atol=1e-12)


def test_json_round_trip(tmp_path: Path) -> None:
    m = _model()
    path = tmp_path / "model.json"
    m.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "softarm.lpv_model" and doc["version"] == 2
    assert doc["link_mass"] == {"value": 0.2, "unit": "kg"}
    assert doc["axes"]["alpha"]["k"]["unit"] == "N*m/rad"
    back = LPVModel.load(path)
    assert back == m
    assert not list(tmp_path.glob(".model.json.*"))  # no temporary file left behind


def _mutate(tmp_path: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    doc = _model().to_dict()
    edit(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d.update(format="other"), "'format'"),
        (lambda d: d.update(version=3), "'version'"),
        (lambda d: d.pop("radius"), "'radius'"),
        (lambda d: d["link_mass"].update(unit="g"), "'link_mass.unit'"),
        (lambda d: d["link_mass"].update(value="heavy"), "'link_mass.value'"),
        (lambda d: d["link_mass"].update(value=-1.0), "link_mass_kg"),
        (lambda d: d["pbar_range"].update(value=[2.0, 1.0]), "pbar_range_bar"),
        (lambda d: d["axes"]["beta"].pop("T"), "'axes.beta.T'"),
        (lambda d: d["axes"]["alpha"]["k"].update(unit="N*m"), "'axes.alpha.k.unit'"),
        (lambda d: d["axes"]["alpha"]["d"].update(coeffs=[]), "'axes.alpha.d.coeffs'"),
        (lambda d: d["axes"]["alpha"]["d"]["coeffs"].__setitem__(1, None), r"coeffs\[1\]"),
        (lambda d: d["axes"]["alpha"]["eta"].update(coeff_cov=[[1.0]]), "coeff_cov"),
        (lambda d: d.update(extra=1), "'extra': unknown field"),
    ],
)
def test_bad_files_name_the_field(tmp_path: Path, edit, field: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ModelFileError, match=field):
        LPVModel.load(_mutate(tmp_path, edit))


def test_unreadable_and_invalid_json(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="cannot read"):
        LPVModel.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": ')
    with pytest.raises(ModelFileError, match=r"bad.json:1:\d+: invalid JSON"):
        LPVModel.load(bad)
    assert issubclass(ModelFileError, ValueError)


def test_transport_delay_in_frf_file_and_version_1() -> None:
    """τ multiplies the FRF by e^{-iωτ} (the rational realisations exclude it), round-trips in
    the version-2 file, and a version-1 file (no delay) loads with τ = 0."""
    from dataclasses import replace

    m0 = _model()
    m = replace(m0, transport_delay_s=0.3, transport_delay_std_s=0.01)
    f = np.array([0.5, 3.0])
    np.testing.assert_allclose(
        m.frf("alpha", f, 1.0), m0.frf("alpha", f, 1.0) * np.exp(-2j * np.pi * f * 0.3), rtol=1e-13
    )
    doc = m.to_dict()
    assert doc["transport_delay"] == {"value": 0.3, "std": 0.01, "unit": "s"}
    back = LPVModel.from_dict(json.loads(json.dumps(doc)))
    assert (back.transport_delay_s, back.transport_delay_std_s) == (0.3, 0.01)
    old = m0.to_dict()
    old["version"] = 1
    del old["transport_delay"]
    assert LPVModel.from_dict(old).transport_delay_s == 0.0
    old["transport_delay"] = doc["transport_delay"]
    with pytest.raises(ModelFileError, match="transport_delay"):
        LPVModel.from_dict(old)  # version 1 has no such field
    with pytest.raises(ValueError, match="transport_delay_s"):
        replace(m0, transport_delay_s=-0.1)
