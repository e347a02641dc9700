"""Ballistic random walk with obstacle avoidance (the thesis' exploration behaviour).

Drive straight ahead; when a proximity sensor facing forward (within
``avoidance_half_angle`` of the heading) reads less than ``obstacle_threshold``,
stop and turn in place by a random angle, then drive straight again. The turn is
open loop (timed from the commanded rate), like a controller that cannot tell
whether its wheels grip. The thesis gives no speeds, threshold or angle
distribution; the defaults are our choice.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator


class BehaviourConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    forward_speed: float = Field(0.15, ge=0.0, description="straight-line speed (m/s)")
    turn_rate: float = Field(math.pi / 2, gt=0.0, description="turning speed in place (rad/s)")
    obstacle_threshold: float = Field(0.1, gt=0.0, description="turn when a forward sensor reads below this (m)")
    avoidance_half_angle: float = Field(
        math.pi / 4, ge=0.0, le=math.pi, description="sensors within this of the heading count as forward (rad)"
    )
    turn_min: float = Field(math.pi / 4, ge=0.0, description="smallest random turn (rad)")
    turn_max: float = Field(math.pi, gt=0.0, description="largest random turn (rad); the side is random too")

    @model_validator(mode="after")
    def _turn_range(self) -> BehaviourConfig:
        if self.turn_min > self.turn_max:
            raise ValueError(f"turn_min {self.turn_min} exceeds turn_max {self.turn_max}")
        return self


class RandomWalk:
    """The controller of every robot: proximity readings in, body twists out."""

    def __init__(self, config: BehaviourConfig, count: int, sensor_angles: np.ndarray, rng: np.random.Generator) -> None:
        self.config = config
        bearing = np.mod(np.asarray(sensor_angles) + math.pi, 2.0 * math.pi) - math.pi
        self._forward = np.abs(bearing) <= config.avoidance_half_angle + 1e-9
        if not self._forward.any():
            raise ValueError("no proximity sensor faces forward within avoidance_half_angle")
        self.turn_left = np.zeros(count)  # signed angle still to turn; 0 = driving straight
        self._rng = rng

    def command(self, proximity: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Speed (m/s) and turn rate (rad/s) per robot from ``(R, sensors)`` proximity distances."""
        cfg = self.config
        blocked_ahead = (proximity[:, self._forward] < cfg.obstacle_threshold).any(axis=1)
        start = (self.turn_left == 0.0) & blocked_ahead
        n = int(start.sum())
        if n:
            angle = self._rng.uniform(cfg.turn_min, cfg.turn_max, n)
            self.turn_left[start] = np.where(self._rng.random(n) < 0.5, -angle, angle)
        turning = self.turn_left != 0.0
        step = np.clip(self.turn_left, -cfg.turn_rate * dt, cfg.turn_rate * dt)
        self.turn_left = np.where(turning, self.turn_left - step, 0.0)
        self.turn_left[np.abs(self.turn_left) < 1e-12] = 0.0
        speed = np.where(turning, 0.0, cfg.forward_speed)
        return speed, step / dt
