"""Property-based fuzzing of the user-input loaders: every bad input gets a clear error naming
the field (ConfigError / DataFileError), never another exception, and a valid input loads."""

from __future__ import annotations

import math
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softarm.config import ConfigError, SoftarmConfig, build_config, config_to_dict, load_config
from softarm.sysid.csvdata import DataFileError, Segment, load_csv

DEFAULT = config_to_dict(SoftarmConfig())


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
        assert isinstance(cfg, SoftarmConfig)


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
        assert "cannot parse YAML" in str(exc) and "python/object" in str(exc)
    assert yaml.safe_load("a: 1") == {"a": 1}
