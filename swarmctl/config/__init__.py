"""Configuration, split by who may know it (see scenario.py):

* `WorldConfig`      [world]   ground truth: only the simulator and the referee
* `SearchModel`      [model]   the search every robot runs
* `RuntimeSettings`  [runtime] a robot process's rates and timeouts
* `MissionFacts`     [mission] what a robot is told of the world (never a target position)
* `RobotConfig`      model + mission facts: everything the search core is given
"""

from .fields import ConfigError
from .model import Eq6Reading, Roaming, Search, SearchModel, SpiralHeading, Stack
from .robot import MissionFacts, RobotConfig
from .runtime import RuntimeSettings, SensorSource
from .scenario import (
    Scenario,
    load_robot_file,
    load_scenario,
    robot_file_text,
    scenario,
    scenario_from_mapping,
    scenario_text,
)
from .world import WorldConfig

__all__ = [
    "ConfigError",
    "Eq6Reading",
    "MissionFacts",
    "Roaming",
    "RobotConfig",
    "RuntimeSettings",
    "SensorSource",
    "Scenario",
    "Search",
    "SearchModel",
    "SpiralHeading",
    "Stack",
    "WorldConfig",
    "load_robot_file",
    "load_scenario",
    "robot_file_text",
    "scenario",
    "scenario_from_mapping",
    "scenario_text",
]
