"""A fake camera: sees the other fake robots of the fake world and reports them as the OAK-D detector would.

Once a frame it writes one ``hardware.camera_link`` line on its pseudo-terminal:
the nearest other robot whose centre is within ``max_range``, inside the field
of view and not behind a wall, as red pixels (more when nearer), its range and
bearing from the observer's centre with Gaussian noise, and a confidence that
falls with distance; or no robot.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from pydantic import BaseModel, Field

from common.types import Pose2, wrap_angle
from hardware.camera_link import format_line
from hardware.fakes.link import FakeSerialDevice, FaultConfig
from hardware.fakes.world import SegmentWorld


class FakeCameraConfig(BaseModel):
    frequency_hz: float = Field(10.0, gt=0)
    fov: float = Field(math.radians(69.0), gt=0, le=2 * math.pi, description="horizontal field of view (OAK-D: 69 deg)")
    max_range: float = Field(3.0, gt=0, description="farthest robot whose LEDs show as a blob (m)")
    range_sigma: float = Field(0.03, ge=0, description="noise of a sighting's range (m)")
    bearing_sigma: float = Field(0.02, ge=0, description="noise of a sighting's bearing (rad)")
    red_pixels_at_1m: int = Field(2000, ge=1, description="blob size of a robot 1 m away; it falls with the square")
    body_radius: float = Field(0.1, ge=0, description="a wall nearer than the robot's centre minus this hides it")


class FakeCamera(FakeSerialDevice):
    """Reports, every frame, the nearest robot of ``others()`` that the robot at ``observer()`` sees."""

    def __init__(
        self,
        world: SegmentWorld,
        observer: Callable[[], Pose2],
        others: Callable[[], Sequence[Pose2]],
        config: FakeCameraConfig | None = None,
        link_path: str | None = None,
        faults: FaultConfig | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(link_path, faults, seed)
        self.world = world
        self.observer = observer
        self.others = others
        self.config = config or FakeCameraConfig()
        self.sightings = 0
        self._next_frame = 0.0

    def in_view(self) -> tuple[float, float] | None:
        """True range and bearing of the nearest robot in view, or None."""
        me, c = self.observer(), self.config
        best = None
        for other in self.others():
            distance = me.distance(other)
            heading = math.atan2(other.y - me.y, other.x - me.x)
            bearing = wrap_angle(heading - me.theta)
            if not (0.0 < distance <= c.max_range and abs(bearing) <= c.fov / 2):
                continue
            if self.world.ranges(me, np.array([heading]))[0] < distance - c.body_radius:
                continue  # a wall in between
            if best is None or distance < best[0]:
                best = (distance, bearing)
        return best

    def _on_bytes(self, data: bytes) -> None:
        """The camera takes no commands."""

    def _tick(self, now: float) -> None:
        if now < self._next_frame:
            return
        self._next_frame = now + 1.0 / self.config.frequency_hz
        seen = self.in_view()
        if seen is None:
            self._emit(format_line(self._rng.randint(0, 40), False, None))
            return
        c, (distance, bearing) = self.config, seen
        noisy = (max(0.05, distance + self._rng.gauss(0.0, c.range_sigma)),
                 wrap_angle(bearing + self._rng.gauss(0.0, c.bearing_sigma)),
                 max(0.05, 1.0 - distance / (2 * c.max_range)))
        self.sightings += 1
        self._emit(format_line(int(c.red_pixels_at_1m / max(distance, 0.2) ** 2), True, noisy))
