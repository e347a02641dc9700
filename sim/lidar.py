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
from dataclasses import dataclass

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
        """One scan per pose ``(x, y, theta)``; each robot's own body is transparent to it.

        The noise is drawn now, so the random stream is the same whichever scans are read. The
        rays are cast when the first scan's ranges are read, for all robots at once: a node
        that takes every fifth sweep makes the other four cost nothing.
        """
        cfg = self.config
        noise = self._rng.standard_normal((len(poses), self.fan.count))
        dropout = self._rng.random((len(poses), int(self._in_sector.sum())))
        sweep = _Sweep(cfg, self.fan, self._in_sector, poses, robot_ids, occluders, noise, dropout)
        return [_DeferredScan.of(sweep, row, stamp, self.fan.angle_min, self.fan.increment, cfg.range_min, cfg.range_max)
                for row in range(len(poses))]


@dataclass(eq=False)
class _Sweep:
    """One instant's sweep of a set of robots: the world as it stood and the noise drawn for it."""

    config: LidarConfig
    fan: Fan
    in_sector: np.ndarray  # (beams,) bool: the beams of the zero sector
    poses: np.ndarray
    robot_ids: np.ndarray
    occluders: Occluders | None
    noise: np.ndarray | None  # (robots, beams) standard normal range noise
    dropout: np.ndarray | None  # (robots, beams in the zero sector) uniform draws
    _ranges: np.ndarray | None = None

    def ranges(self) -> np.ndarray:
        """(robots, beams) float32 ranges, cast on the first call."""
        if self._ranges is None:
            cfg = self.config
            ranges = cast_fans(self.poses[:, :2], self.poses[:, 2], self.fan, self.occluders, cfg.range_max, self.robot_ids)
            ranges += cfg.range_sigma * self.noise  # inf stays inf
            ranges[ranges < cfg.range_min] = 0.0
            ranges[ranges >= cfg.range_max] = np.inf
            sector = ranges[:, self.in_sector]
            sector[self.dropout < cfg.zero_sector_fill] = 0.0
            ranges[:, self.in_sector] = sector
            self._ranges = ranges.astype(np.float32)
            self.occluders = self.noise = self.dropout = None  # only the cast needed them
        return self._ranges


class _DeferredScan(Scan):
    """A :class:`Scan` whose ``ranges`` slot is filled from its sweep when first read.

    Until then the slot is unset, so reading it fails over to ``__getattr__``.
    """

    __slots__ = ("_sweep", "_row")

    @classmethod
    def of(cls, sweep: _Sweep, row: int, stamp: float, angle_min: float, angle_increment: float,
           range_min: float, range_max: float) -> _DeferredScan:
        scan = object.__new__(cls)
        fields = {"stamp": stamp, "angle_min": angle_min, "angle_increment": angle_increment,
                  "range_min": range_min, "range_max": range_max, "_sweep": sweep, "_row": row}
        for name, value in fields.items():
            object.__setattr__(scan, name, value)  # Scan is frozen
        return scan

    def __getattr__(self, name: str):
        if name != "ranges":
            raise AttributeError(name)
        ranges = self._sweep.ranges()[self._row]
        object.__setattr__(self, "ranges", ranges)
        object.__setattr__(self, "_sweep", None)  # the sweep goes once every scan of it has been read
        return ranges
