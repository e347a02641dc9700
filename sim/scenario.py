"""Scenarios: an arena, robots and their initial poses, duration, every setting, and injected faults.

A scenario is one YAML file, the *run file* of `graphslam sim`: the world
(arena, robots, sensors, behaviour), the robots' pipeline (the node's
``slam``, ``grid``, ``protocol`` and ``swarm`` sections, as every robot's
configuration has them) and ``faults``. The six thesis scenarios ship with the
package (``sim/scenarios/thesis-N.yaml``; thesis-1 states every setting, the
others and variants such as ``thesis-1-unknown-frames`` ``extends`` the
nearest one and state what differs, as the thesis describes them) and load by name;
:func:`load_scenario` is the one loader, :class:`ScenarioError` its one error.
"""

from __future__ import annotations

import difflib
import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from common.geometry import GeometryError, rectangle, regular_polygon
from common.settings import ConfigError, deep_merge, read_yaml_mapping, validate
from node.behaviour import BehaviourConfig
from node.config import NodeConfig
from sim.arena import Arena
from sim.camera import CameraConfig
from sim.lidar import LidarConfig
from sim.proximity import ProximityConfig
from sim.robot import RobotConfig

Point = tuple[float, float]


class ScenarioError(ConfigError):
    """A scenario that cannot be loaded or does not describe a runnable world."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PolygonShape(_Strict):
    kind: Literal["polygon"] = "polygon"
    vertices: list[Point] = Field(min_length=3)

    def vertices_array(self) -> np.ndarray:
        return np.array(self.vertices, dtype=float)


class RegularPolygonShape(_Strict):
    kind: Literal["regular_polygon"] = "regular_polygon"
    centre: Point = (0.0, 0.0)
    radius: float = Field(gt=0.0, description="centre-to-vertex distance (m)")
    sides: int = Field(6, ge=3)
    rotation: float = Field(0.0, description="bearing of the first vertex from +x (rad)")

    def vertices_array(self) -> np.ndarray:
        return regular_polygon(self.centre, self.radius, self.sides, self.rotation)


class RectangleShape(_Strict):
    kind: Literal["rectangle"] = "rectangle"
    centre: Point = (0.0, 0.0)
    size: Point = Field(description="width along x and height along y before rotation (m)")
    rotation: float = Field(0.0, description="rad, counter-clockwise")

    def vertices_array(self) -> np.ndarray:
        return rectangle(self.centre, self.size, self.rotation)


Shape = Annotated[PolygonShape | RegularPolygonShape | RectangleShape, Field(discriminator="kind")]


class ArenaSpec(_Strict):
    """Free space = union of ``rooms`` minus ``obstacles`` (rooms that join must overlap)."""

    rooms: list[Shape] = Field(min_length=1)
    obstacles: list[Shape] = Field(default_factory=list)

    def build(self) -> Arena:
        return Arena([r.vertices_array() for r in self.rooms], [o.vertices_array() for o in self.obstacles])


class RobotSpec(_Strict):
    name: str | None = Field(None, description="defaults to rvr<index>")
    pose: tuple[float, float, float] = Field(description="initial x, y (m) and heading (rad) in the world frame")


class Faults(_Strict):
    slam_down: list[str | int] = Field(default_factory=list, description="robots whose SLAM never starts (thesis exp. 3)")
    remove: dict[str | int, int] = Field(default_factory=dict, description="robot -> step at which it leaves the run")
    drop_probability: float = Field(0.0, ge=0.0, le=1.0, description="each receiver loses a message with this probability")
    latency: float = Field(0.0, ge=0.0, description="bus delivery delay [s]")


class Scenario(NodeConfig):
    """A world, the node settings every robot in it runs with, and the faults injected."""

    name: str = Field(min_length=1)
    description: str = ""
    arena: ArenaSpec
    robots: list[RobotSpec] = Field(min_length=1)
    steps: int = Field(gt=0, description="simulation steps")
    dt: float = Field(0.1, gt=0.0, description="seconds per step")
    robot: RobotConfig = Field(default_factory=RobotConfig)
    lidar: LidarConfig = Field(default_factory=LidarConfig)
    proximity: ProximityConfig = Field(default_factory=ProximityConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    behaviour: BehaviourConfig = Field(default_factory=BehaviourConfig)
    faults: Faults = Field(default_factory=Faults)

    @field_validator("robots")
    @classmethod
    def _unique_names(cls, robots: list[RobotSpec]) -> list[RobotSpec]:
        names = [r.name or f"rvr{i}" for i, r in enumerate(robots)]
        if len(set(names)) != len(names):
            raise ValueError(f"robot names must be unique, got {names}")
        return [RobotSpec(name=n, pose=r.pose) for n, r in zip(names, robots)]

    @model_validator(mode="after")
    def _faults_name_robots_and_steps(self) -> Scenario:
        self.slam_down_ids
        for step in self.removals.values():
            if not 1 <= step <= self.steps:
                raise ValueError(f"faults.remove step {step} outside 1..{self.steps}")
        return self

    def robot_id(self, ref: str | int) -> int:
        """The index of robot ``ref`` (its name, or its index as a number or a string)."""
        names = [r.name for r in self.robots]
        if isinstance(ref, int) or ref.isdigit():
            if 0 <= int(ref) < len(names):
                return int(ref)
        elif ref in names:
            return names.index(ref)
        raise ValueError(f"faults name robot {ref!r}, not one of {names}")

    @property
    def slam_down_ids(self) -> frozenset[int]:
        return frozenset(self.robot_id(r) for r in self.faults.slam_down)

    @property
    def removals(self) -> dict[int, int]:
        """Robot id -> the step at which it leaves the run."""
        return {self.robot_id(r): step for r, step in self.faults.remove.items()}

    def node_config(self, robot_id: int | None = None) -> NodeConfig:
        """The robots' pipeline settings; for ``robot_id``, with its SLAM off when a fault says so."""
        node = NodeConfig.model_validate(self.model_dump(include=set(NodeConfig.model_fields)))
        if robot_id is not None and robot_id in self.slam_down_ids:
            node.swarm.pose_source = "off"
        return node

    @property
    def duration(self) -> float:
        """Simulated seconds."""
        return self.steps * self.dt

    @property
    def initial_poses(self) -> np.ndarray:
        return np.array([r.pose for r in self.robots], dtype=float)

    def build_arena(self) -> Arena:
        """The arena, after checking that every robot starts in free space, clear of walls and of the others."""
        try:
            arena = self.arena.build()
        except GeometryError as exc:  # an ArenaError, or a degenerate shape
            raise ScenarioError(f"scenario {self.name!r}: {exc}") from exc
        poses = self.initial_poses
        radius = self.robot.collision_radius
        bad = np.flatnonzero(arena.disc_collides(poses[:, :2], radius))
        if len(bad):
            names = [self.robots[i].name for i in bad]
            raise ScenarioError(f"scenario {self.name!r}: robots {names} start outside free space or touch a wall")
        gap = np.linalg.norm(poses[:, None, :2] - poses[None, :, :2], axis=-1)
        np.fill_diagonal(gap, math.inf)
        if (gap < 2.0 * radius).any():
            i, j = np.argwhere(gap < 2.0 * radius)[0]
            raise ScenarioError(
                f"scenario {self.name!r}: robots {self.robots[i].name} and {self.robots[j].name} start overlapping"
            )
        return arena

    # --- YAML ---------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Any, source: str = "<scenario>") -> Scenario:
        if not isinstance(data, dict):
            raise ScenarioError(f"{source}: a scenario must be a YAML mapping")
        try:
            return validate(cls, data, source)
        except ConfigError as exc:
            raise ScenarioError(str(exc)) from None

    def to_yaml(self, path: str | Path | None = None) -> str:
        """The scenario as YAML text (written to ``path`` when given)."""
        text = yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)
        if path is not None:
            Path(path).write_text(text)
        return text


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    folder = resources.files("sim") / "scenarios"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _scenario_source(name_or_path: str | Path, relative_to: Path | None = None):
    """The file of a built-in scenario name, or of a path (relative to ``relative_to``'s folder when given)."""
    text = str(name_or_path)
    if text in builtin_scenarios():
        return resources.files("sim") / "scenarios" / f"{text}.yaml"
    source = Path(name_or_path)
    if relative_to is not None and not source.is_absolute():
        source = Path(str(relative_to)).parent / source
    if not source.is_file():
        close = difflib.get_close_matches(text, builtin_scenarios(), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ScenarioError(f"no built-in scenario or file named {text!r} ({hint}built-ins: {', '.join(builtin_scenarios())})")
    return source


def _scenario_data(name_or_path: str | Path, relative_to: Path | None = None, depth: int = 0) -> dict[str, Any]:
    """A run file's mapping, with ``extends: <scenario>`` resolved: the named scenario's mapping
    deep-merged under this file's keys (so a variant states only what it changes)."""
    if depth > _MAX_EXTENDS:
        raise ScenarioError(f"{name_or_path}: more than {_MAX_EXTENDS} levels of 'extends' (a cycle?)")
    source = _scenario_source(name_or_path, relative_to)
    try:
        data = read_yaml_mapping(source, "a scenario mapping")
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ScenarioError(f"{name_or_path}: 'extends' must name a scenario (a built-in name or a YAML path)")
    return deep_merge(_scenario_data(base, source, depth + 1), data)


_MAX_EXTENDS = 8


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """A built-in scenario by name (``thesis-1`` ... ``thesis-6``) or a run file by path, ``overrides``
    deep-merged over it, validated and with its arena built (so every error surfaces here)."""
    data = _scenario_data(name_or_path)
    scenario = Scenario.from_dict(deep_merge(data, overrides or {}), source=str(name_or_path))
    scenario.build_arena()
    return scenario
