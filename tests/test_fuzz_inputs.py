"""Property-based fuzzing of the user-input loaders: every bad input gets a clear error naming
the field (ConfigError / DataFileError), never another exception, and a valid input loads."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softarm.config import ConfigError, config_to_dict
from softarm.simconfig import SimConfig, build_config, load_config
from softarm.sysid.csvdata import DataFileError, Segment, load_csv

DEFAULT = config_to_dict(SimConfig())


def _paths(tree: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in tree.items():
        p = f"{prefix}{k}"
        out += _paths(v, p + ".") if isinstance(v, dict) else [p]
    return out


LEAVES = _paths(DEFAULT)
values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.lists(st.floats(allow_nan=True), max_size=4),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)


def _set(tree: dict, path: str, value: object) -> None:
    parts = path.split(".")
    for p in parts[:-1]:
        tree = tree.setdefault(p, {}) if isinstance(tree.get(p, {}), dict) else {}
    tree[parts[-1]] = value


@settings(max_examples=2000, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([*LEAVES, "bogus", "twin.bogus"]), values), max_size=4))
def test_fuzz_config_values(edits: list[tuple[str, object]]) -> None:
    data: dict = {}
    for path, value in edits:
        _set(data, path, value)
    try:
        cfg = build_config(data)
    except ConfigError as exc:
        msg = str(exc)
        assert msg and ":" in msg  # "<field path>: <what is wrong>"
    else:
        assert isinstance(cfg, SimConfig)


@settings(max_examples=1000, deadline=None)
@given(st.text(max_size=40), st.text(max_size=20))
def test_fuzz_set_overrides(key: str, value: str) -> None:
    try:
        load_config(overrides=[f"{key}={value}"])
    except ConfigError as exc:
        assert str(exc)


@settings(
    max_examples=500, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.text(max_size=200))
def test_fuzz_config_files(tmp_path: Path, text: str) -> None:
    for suffix in (".yaml", ".toml"):
        p = tmp_path / f"c{suffix}"
        p.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            load_config(p)
        except ConfigError as exc:
            assert str(exc)


# --- recorded data: mutations of a valid file --------------------------------------------------
def _valid_rows() -> list[list[str]]:
    rows = []
    f, fs = 2.0, 100.0
    for k in range(6 * 50):
        t = k / fs
        u = 0.1 * math.sin(2 * math.pi * f * t)
        rows.append([f"{t:.6f}", "1.0", f"{f}", f"{u:.6f}", "0.0", f"{5 * u:.6f}", "0.1"])
    return rows


HEADER = "time_s,pbar_bar,freq_hz,dp_alpha_bar,dp_beta_bar,alpha_deg,beta_deg"
VALID = _valid_rows()
cell = st.one_of(
    st.sampled_from(["", "nan", "inf", "-inf", "1e309", "abc", "1,2", " ", "0x10", "--1"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=4),
)


@settings(
    max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(
        st.tuples(st.integers(0, len(VALID) - 1), st.integers(0, 7), cell), min_size=1, max_size=3
    ),
    st.booleans(),
)
def test_fuzz_mutated_data_files(
    tmp_path: Path, edits: list[tuple[int, int, str]], drop: bool
) -> None:
    rows = [list(r) for r in VALID]
    for i, j, v in edits:
        if j < len(rows[i]) and j < 7:
            rows[i][j] = v
        elif drop:
            rows[i] = rows[i][:3]  # a short row
        else:
            rows[i].append(v)  # a long row
    p = tmp_path / "data.csv"
    p.write_text(
        HEADER + "\n" + "\n".join(",".join(r) for r in rows) + "\n", errors="surrogatepass"
    )
    try:
        segs = load_csv(p)
    except DataFileError as exc:
        msg = str(exc)
        assert msg.startswith(f"{p}:")  # file:line:column
    else:
        assert all(isinstance(s, Segment) for s in segs)


def test_valid_file_loads(tmp_path: Path) -> None:
    p = tmp_path / "ok.csv"
    p.write_text(HEADER + "\n" + "\n".join(",".join(r) for r in VALID) + "\n")
    segs = load_csv(p)
    assert len(segs) == 1 and segs[0].t_s.size == len(VALID)


def test_yaml_loader_is_safe(tmp_path: Path) -> None:
    """No object construction from files a user may receive (R13)."""
    p = tmp_path / "evil.yaml"
    p.write_text("twin: !!python/object/apply:os.system ['true']\n")
    try:
        load_config(p)
    except ConfigError as exc:
        assert "cannot parse" in str(exc) and "python/object" in str(exc)
    assert yaml.safe_load("a: 1") == {"a": 1}


# --- issue #10: structured files (config, model, waypoints) -----------------------------------
# Each generated document mixes the classes the strict loader must answer in one line: deep
# nesting (beyond the 32-level limit), duplicate keys, YAML-1.1-only numbers, non-finite and
# huge numbers, a byte-order mark, bytes that are not UTF-8.
_odd_scalars = st.sampled_from(
    ["1_0", "1:30", "010", "0b11", "1e308", "-1e308", "1e999", ".nan", ".inf", "NaN", "yes", "~"]
)
_nested = st.integers(0, 120).map(lambda n: "[" * n + "1" + "]" * n)
_yaml_doc = st.one_of(
    st.tuples(st.sampled_from(LEAVES), st.one_of(_odd_scalars, _nested)).map(
        lambda kv: (
            "\n".join("  " * i + f"{p}:" for i, p in enumerate(kv[0].split(".")[:-1]))
            + "\n"
            + "  " * (kv[0].count("."))
            + f"{kv[0].split('.')[-1]}: {kv[1]}\n"
        )
    ),
    st.integers(0, 120).map(lambda n: "".join("  " * i + "- \n" for i in range(n))),
    st.sampled_from(["a: 1\na: 2\n", "a: &a [*a]\n", "a: {b: 1, b: 2}\n"]),
    st.text(max_size=60),
)
_json_doc = st.one_of(
    st.integers(0, 3000).map(lambda n: "[" * n + "]" * n),
    st.sampled_from(['{"a": 1, "a": 2}', '{"a": NaN}', '{"a": 1e400}', '{"a": -Infinity}']),
    st.text(max_size=60),
)
_wrap = st.sampled_from([b"", b"\xef\xbb\xbf", b"\xff", b"\xc3("])


def _assert_one_line(exc: BaseException, path: Path) -> None:
    msg = str(exc)
    assert msg and "\n" not in msg, msg
    # A schema error after a successful parse names the field (the config schema's format).
    assert str(path.name) in msg or (isinstance(exc, ConfigError) and ": " in msg), msg


@settings(
    max_examples=800, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.one_of(_yaml_doc.map(lambda t: (".yaml", t)), _json_doc.map(lambda t: (".json", t))), _wrap
)
def test_fuzz_structured_files(tmp_path: Path, doc: tuple[str, str], prefix: bytes) -> None:
    """Config (YAML), model (JSON) and waypoint (both) loaders: only their own one-line errors."""
    from softarm.control.trajectories import TrajectoryError
    from softarm.control.waypoints import load_trajectory
    from softarm.model.lpv import LPVModel, ModelFileError

    suffix, text = doc
    p = tmp_path / f"f{suffix}"
    p.write_bytes(prefix + text.encode("utf-8", errors="surrogatepass"))
    loaders: list[tuple[object, type[Exception]]] = [(load_trajectory, TrajectoryError)]
    loaders.append(
        (load_config, ConfigError) if suffix == ".yaml" else (LPVModel.load, ModelFileError)
    )
    for load, err in loaders:
        try:
            load(p)  # type: ignore[operator]
        except err as exc:
            _assert_one_line(exc, p)


def _model_doc() -> dict:
    from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

    ax = AxisModel(
        ParamPolynomial((8.0,)),
        ParamPolynomial((0.003,)),
        ParamPolynomial((0.13,)),
        ParamPolynomial((-1.0, 10.0)),
    )
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax).to_dict()


MODEL_DOC = _model_doc()
_extreme = st.one_of(
    st.sampled_from([0.0, -1.0, 1e9, 1e-9, -1e-9, 1e308, -1e308, 1e-308, 10**400]),
    st.floats(allow_nan=False, allow_infinity=False),
)


@settings(
    max_examples=800, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["alpha", "beta"]),
            st.sampled_from(["eta", "T", "d", "k"]),
            st.integers(0, 2),
            _extreme,
        ),
        min_size=1,
        max_size=3,
    ),
    st.sampled_from([None, (1.0, 1.2), (0.0, 5.0), (1.0, 1.0000001)]),
)
def test_fuzz_model_values(tmp_path: Path, edits: list, rng: tuple[float, float] | None) -> None:
    """η = 1e9, k = 1e-9, k < 0 inside the range...: ModelFileError (one line) or a model that
    passes the plausibility gate; never another exception."""
    import copy
    import json

    from softarm.model.lpv import LPVModel, ModelFileError

    doc = copy.deepcopy(MODEL_DOC)
    for ax, name, j, v in edits:
        coeffs = doc["axes"][ax][name]["coeffs"]
        coeffs += [0.0] * (j + 1 - len(coeffs))
        coeffs[j] = v
    if rng is not None:
        doc["pbar_range"]["value"] = list(rng)
    p = tmp_path / "m.json"
    p.write_text(json.dumps(doc))
    try:
        model = LPVModel.load(p)
    except ModelFileError as exc:
        _assert_one_line(exc, p)
    else:
        lo, hi = model.pbar_range_bar
        for ax in ("alpha", "beta"):
            for pb in np.linspace(lo, hi, 7):
                prm = model.axis_params(ax, float(pb))  # positive, or it would have been refused
                assert 1e-3 <= prm.eta / prm.k <= 1e2


_wp_value = st.one_of(
    st.sampled_from([".nan", ".inf", "-.inf", "1e308", "-1e308", "1e999", "1_0", "0x10", "yes"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
)


@settings(
    max_examples=800, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 2),
            st.sampled_from(
                [
                    "alpha_deg",
                    "beta_deg",
                    "pbar_bar",
                    "duration_s",
                    "hold_s",
                    "mass_kg",
                    "t_s",
                    "bogus",
                ]
            ),
            _wp_value,
        ),
        min_size=1,
        max_size=3,
    ),
    st.sampled_from([".yaml", ".json"]),
)
def test_fuzz_waypoint_values(tmp_path: Path, edits: list, suffix: str) -> None:
    """NaN/inf/1e308/huge-int/ambiguous values in waypoint fields: TrajectoryError naming the
    file (and, for a field value, the waypoint and field)."""
    from softarm.control.trajectories import TrajectoryError
    from softarm.control.waypoints import load_trajectory

    wps = [{"alpha_deg": "0", "beta_deg": "0", "pbar_bar": "1.1"},
           {"alpha_deg": "10", "beta_deg": "0", "pbar_bar": "1.1", "duration_s": "1"},
           {"alpha_deg": "0", "beta_deg": "5", "pbar_bar": "1.1", "duration_s": "1"}]  # fmt: skip
    for i, key, v in edits:
        wps[i][key] = v
    if suffix == ".yaml":
        text = "waypoints:\n" + "".join(
            "  - {" + ", ".join(f"{k}: {v}" for k, v in w.items()) + "}\n" for w in wps
        )
    else:
        jv = {".nan": "NaN", ".inf": "Infinity", "-.inf": "-Infinity", "yes": '"yes"'}
        text = (
            '{"waypoints": ['
            + ", ".join(
                "{" + ", ".join(f'"{k}": {jv.get(v, v)}' for k, v in w.items()) + "}" for w in wps
            )
            + "]}"
        )
    p = tmp_path / f"wp{suffix}"
    p.write_text(text)
    try:
        load_trajectory(p)
    except TrajectoryError as exc:
        _assert_one_line(exc, p)


# --- issue #10: recorded data with extreme values, BOM, p̄ in other units, noisy p̄ -------------
@settings(
    max_examples=500, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(
        st.tuples(
            st.integers(0, len(VALID) - 1),
            st.integers(0, 6),
            st.sampled_from(
                [
                    "1e300",
                    "-1e300",
                    "1e308",
                    "-1e308",
                    "1e-308",
                    "1e30",
                    "1000",
                    "1100",
                    "100000",
                    "181",
                    "-181",
                    "1e10",
                ]
            ),
        ),
        max_size=3,
    ),
    st.sampled_from(["bom", "mbar", "noisy", "plain"]),
)
def test_fuzz_data_extremes(tmp_path: Path, edits: list, variant: str) -> None:
    rows = [list(r) for r in VALID]
    rng = np.random.default_rng(len(edits))
    for k, r in enumerate(rows):
        if variant == "mbar":
            r[1] = "1000.0"
        elif variant == "noisy" and k % 3 == 0:
            r[1] = f"{1.0 + 0.001 * rng.standard_normal():.5f}"
    for i, j, v in edits:
        rows[i][j] = v
    p = tmp_path / "data.csv"
    body = HEADER + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    p.write_bytes((b"\xef\xbb\xbf" if variant == "bom" else b"") + body.encode())
    try:
        segs = load_csv(p, pbar_range_bar=(1.0, 1.2) if variant == "mbar" else None)
    except DataFileError as exc:
        msg = str(exc)
        assert msg.startswith(f"{p}:") and "\n" not in msg, msg
        if variant == "mbar" and not edits:
            assert "looks like mbar" in msg
    else:
        assert variant in ("bom", "plain") and all(isinstance(s, Segment) for s in segs)
