"""Bad values are refused with messages naming the field and the allowed range."""

from __future__ import annotations

from pathlib import Path

import pytest

from softarm.config import ConfigError, StackConfig, config_to_dict, load_stack_config
from softarm.simconfig import SimConfig, load_config


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        (
            "twin.mechanics.link_mass_kg=-0.2",
            r"twin\.mechanics\.link_mass_kg: .*allowed range \(0, 5\]",
        ),
        ("arm.load_mass_kg=-1", r"arm\.load_mass_kg: .*allowed range \[0, 5\]"),
        ("experiments.lissajous.pbar_bar=1.5", r"pbar_bar=1\.5 outside arm\.pbar_range_bar"),
        ("safety.max_pressure_bar=4.0", r"max_pressure_bar=4\.0 must be below .*3\.33"),
        ("timing.outer_rate_hz=30", r"outer_rate_hz=30 must divide"),
        ("twin.mocap.rate_hz=300", r"twin\.mocap\.rate_hz=300 must divide"),
        ("twin.mechanics.no_such_key=1", r"twin\.mechanics\.no_such_key: unknown key"),
        ("nonsense=1", r"nonsense: unknown key"),
        ("twin.joint.damping_nms_rad=abc", r"twin\.joint\.damping_nms_rad: "),
        (
            "experiments.identification.holdout_pbar_bar=1.3",
            r"holdout_pbar_bar=1\.3 outside arm\.pbar_range_bar \[1\.0, 1\.2\]",
        ),
        (
            "experiments.identification.pbar_levels_bar=[0.5, 1.1]",
            r"pbar_levels_bar: 0\.5 outside arm\.pbar_range_bar",
        ),
    ],
)
def test_bad_values_refused(override: str, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_config(overrides=[override])


def test_yaml_and_toml_files(tmp_path: Path) -> None:
    y = tmp_path / "c.yaml"
    y.write_text("twin:\n  mechanics:\n    link_mass_kg: 0.25\n")
    t = tmp_path / "c.toml"
    t.write_text("[twin.mechanics]\nlink_mass_kg = 0.3\n")
    assert load_config(y).twin.mechanics.link_mass_kg == 0.25
    assert load_config(t).twin.mechanics.link_mass_kg == 0.3
    # --set wins over the file
    assert load_config(t, ["twin.mechanics.link_mass_kg=0.4"]).twin.mechanics.link_mass_kg == 0.4


def test_bad_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("twin: [1, 2\n")
    with pytest.raises(ConfigError, match="cannot parse"):
        load_config(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(lst)


def test_config_is_frozen() -> None:
    cfg = load_config()
    with pytest.raises(Exception, match="frozen"):
        cfg.twin.mechanics.link_mass_kg = 1.0  # type: ignore[misc]


def test_bad_override_syntax() -> None:
    with pytest.raises(ConfigError, match="expected key=value"):
        load_config(overrides=["twin.mechanics.link_mass_kg"])


def test_holdout_inside_the_span_of_explicit_levels() -> None:
    """With explicit levels the model covers only their span: a hold-out outside it is refused
    at load time (before a 2,570 s experiment), one inside it is accepted."""
    levels = "experiments.identification.pbar_levels_bar=[1.0, 1.05]"
    with pytest.raises(ConfigError, match=r"holdout_pbar_bar=1\.07 outside pbar_levels_bar span"):
        load_config(overrides=[levels])
    ok = load_config(overrides=[levels, "experiments.identification.holdout_pbar_bar=1.02"])
    assert ok.experiments.identification.holdout_pbar_bar == 1.02
    assert load_config(overrides=["experiments.identification.holdout_pbar_bar=null"])


def test_stack_config_holds_no_twin(tmp_path: Path) -> None:
    """The file keeps its ``twin:`` section beside the stack's; the stack's config drops it."""
    f = tmp_path / "c.yaml"
    f.write_text("twin:\n  mechanics:\n    link_mass_kg: 0.25\narm:\n  radius_m: 0.35\n")
    sim = load_config(f, ["twin.mocap.latency_ms=7"])
    assert isinstance(sim, SimConfig) and sim.twin.mocap.latency_ms == 7
    stack = sim.stack()
    assert type(stack) is StackConfig and not hasattr(stack, "twin")
    assert "twin" not in config_to_dict(stack) and stack.arm.radius_m == 0.35
    assert config_to_dict(stack) == {k: v for k, v in config_to_dict(sim).items() if k != "twin"}
    with pytest.raises(ConfigError, match="twin: unknown key"):
        load_stack_config(f)
    (tmp_path / "arm.yaml").write_text("arm:\n  radius_m: 0.35\n")
    assert load_stack_config(tmp_path / "arm.yaml") == stack


def test_unbalanced_placement_names_the_angles_and_the_pressure_it_needs() -> None:
    # [0, 100, 190] is a valid placement (every gap < 180°), but its balance pattern p̄·n/min(n)
    # has n = (1, 0.174, 0.985): at p̄ = 1.2 bar bellows A needs 1.2 / 0.174 = 6.91 bar > 3 bar
    with pytest.raises(ConfigError) as exc:
        load_config(overrides=["arm.bellows_angles_deg=[0,100,190]"])
    msg = str(exc.value)
    assert msg.startswith("arm.bellows_angles_deg: ") and "<root>" not in msg
    assert "Value error" not in msg
    for needle in ("arm.pbar_range_bar", "6.91 bar", "safety.max_pressure_bar", "3 bar", "0.521"):
        assert needle in msg, (needle, msg)
    # the paper's placement over a range reaching the limit names the range itself
    with pytest.raises(ConfigError, match=r"^arm\.pbar_range_bar: at its top \(3\.5 bar\)"):
        load_config(overrides=["arm.pbar_range_bar=[1.0,3.5]"])
    # a root-level message goes under its section, not "<root>"
    with pytest.raises(ConfigError, match=r"^experiments: experiments\.lissajous\.pbar_bar=1\.5"):
        load_config(overrides=["experiments.lissajous.pbar_bar=1.5"])


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ("arm.bellows_angles_deg=[0,120]", r"arm\.bellows_angles_deg: three angles needed .*got 2"),
        ("arm.bellows_angles_deg=[0]", r"^arm\.bellows_angles_deg: three angles needed .*got 1"),
        ("arm.pbar_range_bar=[1]", r"arm\.pbar_range_bar: two values needed .*got 1"),
    ],
)
def test_too_few_values_say_how_many_are_needed(override: str, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern) as exc:
        load_config(overrides=[override])
    assert "Field required" not in str(exc.value) and str(exc.value).count("needed") == 1


@pytest.mark.parametrize(
    ("overrides", "pattern"),
    [
        (["arm.pbar_range=[80,140]"], r"arm\.pbar_range: .*look like kPa .*arm\.pressure_unit=kPa"),
        (["arm.pbar_range=[15,17]"], r"look like kPa .* or psi \(1\.03-1\.17 bar\)"),
        (["arm.pbar_range_bar=[80,140]"], r"arm\.pbar_range_bar .*look like kPa \(0\.8-1\.4 bar\)"),
        (["arm.pbar_range_bar=[6,9]"], r"pbar_range_bar must satisfy [^;]*$"),  # no unit fits
    ],
)
def test_pressure_range_in_another_unit_is_named(overrides: list[str], pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_config(overrides=overrides)
    cfg = load_config(overrides=["arm.pbar_range=[100,120]", "arm.pressure_unit=kPa"])
    assert cfg.arm.pbar_range_bar == pytest.approx((1.0, 1.2))
