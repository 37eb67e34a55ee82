"""Configuration split by who may know it: sections, validation on every field, the legacy flat layout,
and a robot that is never handed the world's ground truth."""

import dataclasses
import tomllib
from pathlib import Path

import pytest

from swarmctl.config import (
    ConfigError,
    MissionFacts,
    Roaming,
    RobotConfig,
    RuntimeSettings,
    Scenario,
    SearchModel,
    WorldConfig,
    load_robot_file,
    load_scenario,
    robot_file_text,
    scenario,
    scenario_text,
)

ROOT = Path(__file__).resolve().parents[2]


def test_a_sectioned_scenario_loads_each_section_into_its_record(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[world]\nrobots = 18\ntargets = [[1200, 900]]\narea_width_m = 1500\n'
                 '[model]\nroaming = "spiral"\n[runtime]\naltitude_m = 15\n')  # fmt: skip
    sc = load_scenario(f)
    assert sc.world.robots == 18 and sc.world.targets == ((1200.0, 900.0),) and sc.world.area_width_m == 1500.0
    assert sc.model.roaming is Roaming.SPIRAL and sc.runtime.altitude_m == 15.0


def test_the_flat_layout_of_swarmctl_0_1_still_loads_and_each_key_finds_its_section(tmp_path):
    f = tmp_path / "old.toml"
    f.write_text('robots = 18\nroaming = "apf-spiral"\nnoise_sigma = 0.01\ntargets = [[400.0, 1300.0]]\n'
                 'area_width_m = 1500.0\narea_height_m = 1500.0\n')  # fmt: skip
    sc = load_scenario(f)
    assert sc.world.robots == 18 and sc.world.noise_sigma == 0.01 and sc.model.roaming is Roaming.APF_SPIRAL
    assert load_scenario(ROOT / "scenarios" / "example.toml").world.robots == 18


def test_a_scenario_prints_and_reloads_to_the_same_scenario(tmp_path):
    sc = scenario(robots=7, targets=((100.0, 200.0),), roaming="spiral", avoid_gain=99.0, command_tries=3)
    f = tmp_path / "round.toml"
    f.write_text(scenario_text(sc))
    assert load_scenario(f) == sc


@pytest.mark.parametrize(
    "text, needle",
    [
        ("[world]\nrobots = -3\n", "robots must be >= 1"),
        ("[world]\nrobots = 2.5\n", "robots must be an integer"),
        ("[world]\nnonsense = 1\n", "unknown key 'nonsense' in [world]"),
        ("[model]\nroaming = 'zigzag'\n", "roaming must be one of spiral, apf-spiral"),
        ("[model]\napf_r3_m = 500.0\n", "APF rings must satisfy"),
        ("[world]\ntargets = [[1, 2, 3]]\n", "targets[0] must be [x_m, y_m]"),
        ("[world]\ntargets = [[5000, 2]]\n", "lies outside the area"),
        ("[world]\nnoise_sigma = nan\n", "noise_sigma must be a finite number"),
        ("[runtime]\nsetpoint_period_s = 4.0\n", "below the vehicle's guided timeout"),
        ("[runtime]\nsetpoint_life_steps = 0.5\n", "setpoint_life_steps must be at least 1 (or 0: no limit)"),
        ("[runtime]\nsetpoint_life_steps = 9\n", "(9 - 0.75) x 1 s = 8.25 s would be the vehicle's GUID_TIMEOUT"),
        ("[mission]\nfrequencies = 3\n", "a robot file, not a scenario"),
        ("robots = 3\n[model]\nroaming = 'spiral'\n", "move it into [world]"),
        ("nonsense = 1\n", "unknown scenario key 'nonsense'"),
        ("robots = [\n", "not valid TOML"),
    ],
)
def test_a_bad_scenario_is_one_clear_error_naming_the_problem(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_scenario(f)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_every_field_of_every_section_is_checked(tmp_path):
    for cls in (WorldConfig, SearchModel, RuntimeSettings, MissionFacts):
        for f in dataclasses.fields(cls):
            assert "check" in f.metadata and f.metadata["doc"], f"{cls.__name__}.{f.name}"
            with pytest.raises(ConfigError, match=f.name):
                cls(**{f.name: "not a value"})


def test_field_names_are_unique_across_a_scenarios_sections():
    names = [f.name for cls in (WorldConfig, SearchModel, RuntimeSettings) for f in dataclasses.fields(cls)]
    assert len(names) == len(set(names))
    with pytest.raises(ConfigError, match="unknown scenario key"):
        Scenario().replace(frobnicate=1)


def _strings_and_numbers(obj):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield k
            yield from _strings_and_numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _strings_and_numbers(v)
    else:
        yield obj


def test_the_robot_file_holds_what_a_robot_may_know_and_no_target_position(tmp_path):
    sc = scenario(targets=((123.25, 456.75), (789.5, 321.125)), area_width_m=900.0, area_height_m=800.0)
    text = robot_file_text(sc.robot_config(), sc.runtime)
    data = tomllib.loads(text)
    assert set(data) == {"mission", "model", "runtime"}
    assert data["mission"]["frequencies"] == 2 and data["mission"]["area_width_m"] == 900.0
    values = set(_strings_and_numbers(data))
    for x, y in sc.world.targets:
        assert x not in values and y not in values
    assert not any("target" in str(k) and "targets" in str(k) for k in values)
    f = tmp_path / "robot.toml"
    f.write_text(text)
    cfg, runtime = load_robot_file(f)
    assert cfg == sc.robot_config() and runtime == sc.runtime


def test_no_field_a_robot_is_given_can_carry_a_position_of_the_world():
    robot_fields = {f.name for cls in (RobotConfig, MissionFacts, SearchModel, RuntimeSettings)
                    for f in dataclasses.fields(cls)}  # fmt: skip
    assert not {"targets", "targets_count", "start_x_m", "start_y_m", "target_min_start_distance_m"} & robot_fields


def test_a_robot_refuses_a_scenario_with_the_world_in_it(tmp_path):
    f = tmp_path / "scenario.toml"
    f.write_text(scenario_text(scenario()))
    with pytest.raises(ConfigError, match="a robot may not be given the world's ground truth"):
        load_robot_file(f)
    f.write_text("targets = [[1.0, 2.0]]\n")
    with pytest.raises(ConfigError, match="a robot may not be given"):
        load_robot_file(f)


def test_the_configuration_reference_lists_every_key_with_its_default():
    from enum import Enum

    from swarmctl.config.fields import field_docs

    doc = (ROOT / "docs" / "configuration.md").read_text()

    def shown(v):
        if isinstance(v, Enum):
            return f'"{v.value}"'
        if isinstance(v, tuple):
            return "[]" if not v else str([list(p) for p in v])
        if isinstance(v, bool):  # as TOML writes it
            return "true" if v else "false"
        return repr(v) if isinstance(v, float) else str(v)

    for cls in (WorldConfig, SearchModel, RuntimeSettings, MissionFacts):
        for name, default, _ in field_docs(cls):
            assert f"| `{name}` | `{shown(default)}` |" in doc, f"docs/configuration.md: {name} = {shown(default)}"
