"""A scenario: the world (ground truth), the swarm's search model and the robots' runtime settings,
as one TOML file with a section each:

    [world]     area, robots, targets, release, signal, bodies, physics, episode length
    [model]     roaming, search, APF, avoidance, task division, PSO, AO, Kalman
    [runtime]   robot process rates and timeouts

A robot process never sees a scenario: it gets a robot file ([mission], [model], [runtime]; see
`robot_file_text`), which the launcher derives with `Scenario.robot_config()`. Files in the flat layout
of swarmctl 0.1 (every key at the top level) still load: each key goes to its section.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .fields import ConfigError, field_names, from_mapping, to_mapping
from .model import SearchModel
from .robot import MissionFacts, RobotConfig
from .runtime import RuntimeSettings
from .world import WorldConfig

SECTIONS: dict[str, Any] = {"world": WorldConfig, "model": SearchModel, "runtime": RuntimeSettings}
ROBOT_SECTIONS: dict[str, Any] = {"mission": MissionFacts, "model": SearchModel, "runtime": RuntimeSettings}
# Which section every field belongs to: field names are unique across a scenario's sections.
SECTION_OF: dict[str, str] = {name: sec for sec, cls in SECTIONS.items() for name in field_names(cls)}
assert len(SECTION_OF) == sum(len(field_names(c)) for c in SECTIONS.values()), "field names must be unique"


@dataclass(frozen=True)
class Scenario:
    world: WorldConfig = field(default_factory=WorldConfig)
    model: SearchModel = field(default_factory=SearchModel)
    runtime: RuntimeSettings = field(default_factory=RuntimeSettings)

    def __post_init__(self) -> None:
        self.runtime.check_steps(self.world.step_s)

    def robot_config(self) -> RobotConfig:
        """What a robot of this scenario may know."""
        return RobotConfig(self.model, MissionFacts.of(self.world))

    def replace(self, **changes: Any) -> Scenario:
        """A copy with fields changed by name (each name belongs to exactly one section)."""
        per: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            sec = SECTION_OF.get(key)
            if sec is None:
                raise ConfigError(f"unknown scenario key {key!r}")
            per.setdefault(sec, {})[key] = value
        parts = {sec: dataclasses.replace(getattr(self, sec), **kv) for sec, kv in per.items()}
        return dataclasses.replace(self, **parts)


def scenario(**flat: Any) -> Scenario:
    """A scenario from defaults and flat keyword overrides: scenario(robots=6, roaming="spiral")."""
    return Scenario().replace(**flat)


def scenario_from_mapping(data: dict[str, Any]) -> Scenario:
    """From a parsed TOML document: the sectioned layout, or the flat layout of swarmctl 0.1."""
    flat = {k: v for k, v in data.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    for name in tables:
        if name not in SECTIONS:
            hint = " (a robot file, not a scenario)" if name == "mission" else ""
            raise ConfigError(f"unknown section [{name}]{hint}; a scenario has [world], [model] and [runtime]")
    if flat and tables:
        key = next(iter(flat))
        where = SECTION_OF.get(key)
        raise ConfigError(f"top-level key {key!r} in a sectioned scenario: move it into [{where or 'world'}]")
    if flat:
        return scenario(**flat)
    parts = {sec: from_mapping(cls, sec, tables.get(sec, {})) for sec, cls in SECTIONS.items()}
    return Scenario(**parts)


def _read_toml(path: str | Path, what: str) -> dict[str, Any]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {p}: {exc.strerror}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {p} is not valid TOML: {exc}") from None


def load_scenario(path: str | Path) -> Scenario:
    data = _read_toml(path, "scenario")
    try:
        return scenario_from_mapping(data)
    except ConfigError as exc:
        raise ConfigError(f"scenario {path}: {exc}") from None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str | list):
        return json.dumps(v)
    return repr(v)


def dumps(sections: dict[str, Any]) -> str:
    """Records as TOML tables, one per section, every field written out."""
    out = []
    for name, rec in sections.items():
        out.append(f"[{name}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in to_mapping(rec).items()]
        out.append("")
    return "\n".join(out)


def scenario_text(sc: Scenario) -> str:
    return dumps({"world": sc.world, "model": sc.model, "runtime": sc.runtime})


def robot_file_text(cfg: RobotConfig, runtime: RuntimeSettings) -> str:
    """The file a robot process is given: what it may know, and nothing of the world's truth."""
    return dumps({"mission": cfg.mission, "model": cfg.model, "runtime": runtime})


def load_robot_file(path: str | Path) -> tuple[RobotConfig, RuntimeSettings]:
    """A robot file. A scenario (with its [world]) is refused: a robot may not know the ground truth."""
    data = _read_toml(path, "robot file")
    if "world" in data or any(not isinstance(v, dict) for v in data.values()):
        raise ConfigError(
            f"{path} is a scenario, not a robot file: a robot may not be given the world's ground truth "
            f"(derive its file with `swarmctl scenario robot {path}`)"
        )
    for name in data:
        if name not in ROBOT_SECTIONS:
            raise ConfigError(f"robot file {path}: unknown section [{name}]; it has [mission], [model], [runtime]")
    try:
        parts = {sec: from_mapping(cls, sec, data.get(sec, {})) for sec, cls in ROBOT_SECTIONS.items()}
        parts["runtime"].check_steps(parts["mission"].step_s)
    except ConfigError as exc:
        raise ConfigError(f"robot file {path}: {exc}") from None
    return RobotConfig(parts["model"], parts["mission"]), parts["runtime"]
