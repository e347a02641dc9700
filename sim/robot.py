"""The Sphero RVR as a differential drive: true motion, wheel odometry, collisions.

The whole fleet is advanced at once with arrays of poses ``(R, 3)`` = (x, y, theta).
Each step the commanded body twist becomes two wheel travels. The ground moves
the robot by the wheel travel less the wheel's slip; the encoders count the
commanded travel plus their own noise. A move that would bring the robot's
collision disc into a wall or another robot is not made at all, while the
encoders still count it: the thesis' experiment-4 failure, where two robots
pushed against each other and their odometry ran away from the truth.

Collisions use a disc (the footprint's inscribed circle by default) so that
turning in place is never blocked; a square turning in a 120° hexagon corner
could otherwise lock for good, which the real, rounded RVR does not. What the
other robots' lidars see is the configured footprint (a square by default).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim.arena import Arena


class OdometryNoise(BaseModel):
    """Wheel-odometry error model (all values are fractions of a wheel's travel)."""

    model_config = ConfigDict(extra="forbid")

    wheel_sigma: float = Field(0.0, ge=0.0, description="std of each wheel's encoder error per step (relative)")
    slip_mean: float = Field(0.0, ge=0.0, lt=1.0, description="mean share of a wheel's travel lost to slip")
    slip_sigma: float = Field(0.0, ge=0.0, description="std of the slip share per wheel and step")


class RobotConfig(BaseModel):
    """Body and drive of one robot (Sphero RVR defaults)."""

    model_config = ConfigDict(extra="forbid")

    footprint: Literal["square", "circle"] = Field("square", description="body shape other robots' sensors see")
    size: float = Field(0.2, gt=0.0, description="side of the square or diameter of the circle (m)")
    collision_radius: float = Field(0.1, gt=0.0, description="radius of the disc used for collisions (m)")
    wheel_base: float = Field(0.18, gt=0.0, description="distance between the left and right tracks (m)")
    odometry: OdometryNoise = Field(default_factory=OdometryNoise)


def integrate(poses: np.ndarray, forward: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Poses after moving ``forward`` metres along the arc that turns by ``rotation`` rad (midpoint rule)."""
    mid = poses[:, 2] + rotation / 2.0
    out = poses.copy()
    out[:, 0] += forward * np.cos(mid)
    out[:, 1] += forward * np.sin(mid)
    out[:, 2] = np.mod(poses[:, 2] + rotation + np.pi, 2.0 * np.pi) - np.pi
    return out


class Fleet:
    """True poses and wheel-odometry poses of every robot.

    ``odometry_poses`` start at the known initial poses, so odometry is expressed
    in the shared world frame (thesis ch. 3: the initial poses are known and the
    odometry is corrected by them).
    """

    def __init__(self, config: RobotConfig, initial_poses: np.ndarray, rng: np.random.Generator) -> None:
        self.config = config
        self.true_poses = np.array(initial_poses, dtype=float).reshape(-1, 3)
        self.odometry_poses = self.true_poses.copy()
        self.active = np.ones(len(self.true_poses), bool)
        self.blocked = np.zeros(len(self.true_poses), bool)  # blocked on the last step
        self.blocked_steps = np.zeros(len(self.true_poses), np.int64)
        self._rng = rng

    def __len__(self) -> int:
        return len(self.true_poses)

    def step(self, arena: Arena, speed: np.ndarray, turn_rate: np.ndarray, dt: float) -> None:
        """Advance every active robot by one ``dt`` under the commanded body twist."""
        half_base = self.config.wheel_base / 2.0
        commanded = np.stack((speed - turn_rate * half_base, speed + turn_rate * half_base), axis=1) * dt
        noise = self.config.odometry
        n = commanded.shape
        slip = np.clip(noise.slip_mean + noise.slip_sigma * self._rng.standard_normal(n), 0.0, 1.0)
        measured = commanded * (1.0 + noise.wheel_sigma * self._rng.standard_normal(n))
        ground = commanded * (1.0 - slip)

        candidate = integrate(self.true_poses, *self._body_motion(ground))
        moving = self.active & (np.hypot(*(candidate[:, :2] - self.true_poses[:, :2]).T) > 0.0)
        blocked = self._blocked(arena, candidate[:, :2], moving)
        move = self.active & ~blocked
        self.true_poses[move] = candidate[move]
        odometry = integrate(self.odometry_poses, *self._body_motion(measured))
        self.odometry_poses[self.active] = odometry[self.active]
        self.blocked = blocked
        self.blocked_steps += blocked

    def _body_motion(self, wheels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        left, right = wheels[:, 0], wheels[:, 1]
        return (left + right) / 2.0, (right - left) / self.config.wheel_base

    def _blocked(self, arena: Arena, centres: np.ndarray, moving: np.ndarray) -> np.ndarray:
        """Moving robots whose disc at ``centres`` would hit a wall, another robot, or another's target.

        Checking against both the others' current and proposed places keeps the
        result independent of robot order; a robot that stays put is never blocked.
        """
        r = self.config.collision_radius
        blocked = np.zeros(len(self), bool)
        idx = np.flatnonzero(moving & self.active)
        if not len(idx):
            return blocked
        blocked[idx] = arena.disc_move_blocked(self.true_poses[idx, :2], centres[idx], r)
        others = np.flatnonzero(self.active)
        for places in (self.true_poses[others, :2], centres[others]):
            gap = np.linalg.norm(centres[idx, None, :] - places[None, :, :], axis=-1)
            gap[idx[:, None] == others[None, :]] = np.inf
            blocked[idx] |= (gap < 2.0 * r).any(axis=1)
        return blocked

    def bodies(self) -> dict[str, np.ndarray]:
        """Active robots' bodies as :meth:`common.raycast.Occluders.with_bodies` keyword arguments."""
        ids = np.flatnonzero(self.active)
        poses = self.true_poses[ids]
        if self.config.footprint == "circle":
            discs = np.column_stack((poses[:, :2], np.full(len(ids), self.config.size / 2.0)))
            return {"discs": discs, "disc_owner": ids}
        half = self.config.size / 2.0
        local = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        corners = poses[:, None, :2] + np.stack(
            (c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]), axis=-1
        )  # (R, 4, 2), counter-clockwise
        segments = np.concatenate((corners, np.roll(corners, -1, axis=1)), axis=-1).reshape(-1, 4)
        return {"segments": segments, "segment_owner": np.repeat(ids, 4)}
