"""Short-range proximity sensors around the body, the input of obstacle avoidance.

A ring of ``count`` sensors, sensor 0 facing forward, each reporting the distance
from the body's edge to the nearest wall or robot along its direction, ``inf``
when nothing is within ``max_range`` (the thesis limits them to 0.4 m, ch. 3.1.1).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.raycast import Fan, Occluders, cast_fans
from sim.robot import RobotConfig


class ProximityConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    count: int = Field(8, ge=1, description="sensors evenly spaced around the body, sensor 0 forward")
    max_range: float = Field(0.4, gt=0.0, description="distance from the body edge beyond which nothing is seen (m)")


class ProximitySensors:
    def __init__(self, config: ProximityConfig, robot: RobotConfig) -> None:
        self.config = config
        self.fan = Fan(0.0, 2.0 * math.pi / config.count, config.count)
        half = robot.size / 2.0
        if robot.footprint == "square":
            a = self.fan.angles
            self._edge = half / np.maximum(np.abs(np.cos(a)), np.abs(np.sin(a)))
        else:
            self._edge = np.full(config.count, half)

    @property
    def angles(self) -> np.ndarray:
        """Sensor bearings in the robot frame (rad)."""
        return self.fan.angles

    def read(self, poses: np.ndarray, robot_ids: np.ndarray, occluders: Occluders) -> np.ndarray:
        """``(R, count)`` distances from each robot's body edge; its own body is ignored."""
        reach = float(self._edge.max()) + self.config.max_range
        ranges = cast_fans(poses[:, :2], poses[:, 2], self.fan, occluders, reach, robot_ids)
        distance = np.maximum(ranges - self._edge[None, :], 0.0)
        distance[distance > self.config.max_range] = np.inf
        return distance
