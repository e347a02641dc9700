"""A simulated 2-D lidar with the YDLidar X4 defaults the thesis used.

505 beams over 360° at 10 Hz, 0.12-10 m, in the robot frame after the driver's
conversion to REP-103 (counter-clockwise, beam 0 at -π). At 10 Hz the thesis saw
about 20 % zero readings clustered in one sector; with its lidar turned 90° to
the right that sector faces the robot's right side (ch. 3.2.3), which is the
default here. Readings are zero when dropped or closer than ``range_min`` (as the
X4 driver reports) and ``+inf`` when nothing is within ``range_max`` (REP-117).
The sweep is taken at one instant (the robot moves ≤ 1.5 cm in 0.1 s).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from common.raycast import Fan, Occluders, cast_fans
from common.types import Scan


class LidarConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    beams: int = Field(505, ge=1, description="beams per sweep")
    rate: float = Field(10.0, gt=0.0, description="sweeps per second (Hz)")
    angle_min: float = Field(-math.pi, description="bearing of beam 0 in the robot frame (rad)")
    fov: float = Field(2.0 * math.pi, gt=0.0, le=2.0 * math.pi, description="angle the beams cover (rad)")
    range_min: float = Field(0.12, ge=0.0, description="closer returns read 0 (m)")
    range_max: float = Field(10.0, gt=0.0, description="farther returns read +inf (m)")
    range_sigma: float = Field(0.01, ge=0.0, description="std of the Gaussian range noise (m); our choice")
    zero_fraction: float = Field(0.2, ge=0.0, lt=1.0, description="expected share of zero readings per sweep")
    zero_sector_centre: float = Field(-math.pi / 2, description="bearing of the sector the zeros cluster in (rad)")
    zero_sector_fill: float = Field(
        0.9, gt=0.0, le=1.0, description="probability that a beam inside the sector reads zero"
    )

    @model_validator(mode="after")
    def _ranges_ordered(self) -> LidarConfig:
        if self.range_min >= self.range_max:
            raise ValueError(f"range_min {self.range_min} must be below range_max {self.range_max}")
        return self

    @property
    def fan(self) -> Fan:
        return Fan(self.angle_min, self.fov / self.beams, self.beams)


class Lidar:
    """Sweeps for a set of robots at once."""

    def __init__(self, config: LidarConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.fan = config.fan
        self._rng = rng
        # beams inside the zero sector: the sector width makes fill × width = zero_fraction of the beams
        bearing = np.mod(self.fan.angles - config.zero_sector_centre + math.pi, 2.0 * math.pi) - math.pi
        half_width = 0.5 * config.fov * min(1.0, config.zero_fraction / config.zero_sector_fill)
        self._in_sector = np.abs(bearing) < half_width

    def sweep(
        self, stamp: float, poses: np.ndarray, robot_ids: np.ndarray, occluders: Occluders
    ) -> list[Scan]:
        """One scan per pose ``(x, y, theta)``; each robot's own body is transparent to it."""
        cfg = self.config
        ranges = cast_fans(poses[:, :2], poses[:, 2], self.fan, occluders, cfg.range_max, robot_ids)
        ranges += cfg.range_sigma * self._rng.standard_normal(ranges.shape)  # inf stays inf
        ranges[ranges < cfg.range_min] = 0.0
        ranges[ranges >= cfg.range_max] = np.inf
        sector = ranges[:, self._in_sector]
        sector[self._rng.random(sector.shape) < cfg.zero_sector_fill] = 0.0
        ranges[:, self._in_sector] = sector
        ranges = ranges.astype(np.float32)
        return [Scan(stamp, row, self.fan.angle_min, self.fan.increment, cfg.range_min, cfg.range_max) for row in ranges]
