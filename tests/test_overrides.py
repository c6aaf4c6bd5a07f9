"""``--set`` overrides and the fully resolved config written beside every run."""

from __future__ import annotations

from pathlib import Path

import pytest

from merrow.config import ConfigError, default_mission_path, load_config, load_mission
from merrow.config.overrides import parse_override, resolved_yaml


def test_override_reaches_nested_files_through_the_vehicle_shortcut() -> None:
    base = load_mission(default_mission_path())
    changed = load_mission(
        default_mission_path(), ["vehicle.mpc.horizon=30", "autonomy.timeout=5", "scenario.current.max_speed=0.7"]
    )
    assert changed.scenario.vehicle.mpc.horizon == 30 and base.scenario.vehicle.mpc.horizon != 30
    assert changed.autonomy.timeout == 5.0
    assert changed.scenario.current.max_speed == 0.7
    assert changed.scenario.vehicle.mass == base.scenario.vehicle.mass  # the rest is untouched


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("vehicle.mpc.horizn=3", "unknown key 'horizn' in scenario.vehicle.mpc"),
        ("autonomy", "expected KEY.PATH=VALUE"),
        ("autonomy.timeout=[1", "not valid YAML"),
        ("fleet.shared_map=false", "fleet is not set"),
        ("autonomy.timeout.x=1", "autonomy.timeout is a single value"),
    ],
)
def test_bad_override_is_one_line_naming_it(override: str, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_mission(default_mission_path(), [override])
    assert len(info.value.problems) == 1
    assert info.value.problems[0].startswith(f"--set {override}: ") and expected in info.value.problems[0]


def test_override_value_is_validated_like_the_file() -> None:
    with pytest.raises(ConfigError) as info:
        load_mission(default_mission_path(), ["vehicle.mass=-1"])
    (problem,) = info.value.problems
    assert "with --set vehicle.mass=-1" in problem and "mass" in problem and "-1" in problem


def test_parse_override_reads_yaml_values() -> None:
    assert parse_override("a.b=3") == (["a", "b"], 3)
    assert parse_override("a=[1, 2]") == (["a"], [1, 2])
    assert parse_override("a.b=rti") == (["a", "b"], "rti")
    assert parse_override("a.b=true") == (["a", "b"], True)


def test_resolved_config_loads_back_to_the_same_config(tmp_path: Path) -> None:
    config = load_mission(default_mission_path(), ["autonomy.timeout=7"])
    path = tmp_path / "config.resolved.yaml"
    path.write_text(resolved_yaml(config, "test"))
    assert load_config(path) == config
