"""The red-LED camera: which other robots a robot perceives, and where.

In the thesis' simulation an omnidirectional camera returns the colour blobs of
nearby robots; on the real robot an OAK-D finds the red blob and its stereo
depth. Here a robot sees another when that robot's centre (its LEDs) is within
``range``, inside the field of view, and no wall lies on the straight line
between them. Other robots do not hide each other (LEDs are on top of the
body). Each sighting reports the true range and bearing plus Gaussian noise
(``range_sigma``, ``bearing_sigma``); with ``misidentify`` > 0 a sighting
names a wrong robot at that rate (a reflection, another robot's LEDs).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.types import Sighting
from sim.arena import Arena


class CameraConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    range: float = Field(1.0, gt=0.0, description="farthest robot perceived (m); our choice, = the protocol's max_distance")
    fov: float = Field(2.0 * math.pi, gt=0.0, le=2.0 * math.pi, description="field of view centred on the heading (rad)")
    range_sigma: float = Field(0.02, ge=0.0, description="Gaussian noise of a sighting's range (m); stereo depth at 1 m")
    bearing_sigma: float = Field(0.02, ge=0.0, description="Gaussian noise of a sighting's bearing (rad)")
    misidentify: float = Field(0.0, ge=0.0, le=1.0, description="share of sightings that name a wrong robot")


def in_view(config: CameraConfig, arena: Arena, poses: np.ndarray) -> np.ndarray:
    """``(R, R)`` bool: ``[i, j]`` when robot ``i`` perceives robot ``j`` (poses ``(R, 3)``)."""
    n = len(poses)
    seen = np.zeros((n, n), bool)
    delta = poses[None, :, :2] - poses[:, None, :2]
    distance = np.hypot(delta[..., 0], delta[..., 1])
    bearing = np.arctan2(delta[..., 1], delta[..., 0]) - poses[:, None, 2]
    bearing = np.mod(bearing + math.pi, 2.0 * math.pi) - math.pi
    candidate = (distance <= config.range) & (np.abs(bearing) <= config.fov / 2.0)
    np.fill_diagonal(candidate, False)
    i, j = np.nonzero(candidate)
    if len(i):
        seen[i, j] = arena.line_of_sight(poses[i, :2], poses[j, :2])
    return seen


def sight(
    config: CameraConfig, seen: np.ndarray, poses: np.ndarray, ids: np.ndarray, stamp: float, rng: np.random.Generator
) -> list[list[Sighting]]:
    """Per observer ``k``, a noisy ``Sighting`` of every robot ``seen[k]`` marks (``ids`` name the rows)."""
    out: list[list[Sighting]] = [[] for _ in range(len(poses))]
    for k, j in zip(*np.nonzero(seen)):
        dx, dy = poses[j, :2] - poses[k, :2]
        distance = math.hypot(dx, dy) + rng.normal(0.0, config.range_sigma)
        bearing = math.atan2(dy, dx) - poses[k, 2] + rng.normal(0.0, config.bearing_sigma)
        who = int(ids[j])
        if config.misidentify and len(ids) > 2 and rng.random() < config.misidentify:
            who = int(rng.choice([int(i) for i in ids if i not in (ids[k], ids[j])]))
        out[k].append(Sighting(stamp, who, max(distance, 0.0), math.remainder(bearing, 2.0 * math.pi)))
    return out
