"""RVR sensor streaming: the streamed services, and odometry out of streaming notifications.

A token names a slot of services; the notification payload is the token (low
nibble; high nibble 0 = valid) and, per service attribute, a big-endian uint32
scaled linearly from 0..2^32-1 onto the attribute's range. Quaternion (service
0x0000, W X Y Z in -1..1) goes in token 1, Locator (0x0006, X Y in
-16000..16000 m) in token 2.

Frames: the locator has +Y forward (along the heading at the last yaw reset) and +X to
the robot's right; its yaw follows the right-hand rule about the vertical axis (SDK:
"yaw ... as a rotation around the (vertical) Z axis following the right hand rule",
ISO 8855), so counter-clockwise is positive. REP-103 odometry is therefore
``x = Y_loc, y = -X_loc, theta = yaw(quaternion)``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from common.types import Odometry, Pose2, wrap_angle
from hardware.rvr.framing import RvrError, RvrPacket


@dataclass(frozen=True, slots=True)
class StreamingService:
    service_id: int
    token: int
    ranges: tuple[tuple[float, float], ...]  # one (min, max) per attribute, in stream order

    SIZE_32_BIT = 0x02

    def configuration(self) -> bytes:
        """Payload of configure-streaming for a slot holding only this service."""
        return struct.pack(">BHB", self.token, self.service_id, self.SIZE_32_BIT)

    def decode(self, data: bytes) -> tuple[float, ...]:
        if len(data) != 4 * len(self.ranges):
            raise RvrError(f"service {self.service_id:#06x}: {len(data)} bytes for {len(self.ranges)} values")
        raw = struct.unpack(f">{len(self.ranges)}I", data)
        return tuple(lo + (hi - lo) * r / 0xFFFFFFFF for r, (lo, hi) in zip(raw, self.ranges))

    def encode(self, values: tuple[float, ...]) -> bytes:
        """The inverse of ``decode`` (used by the fake RVR)."""
        raw = [
            min(max(round((v - lo) / (hi - lo) * 0xFFFFFFFF), 0), 0xFFFFFFFF)
            for v, (lo, hi) in zip(values, self.ranges)
        ]
        return struct.pack(f">{len(raw)}I", *raw)


QUATERNION = StreamingService(0x0000, 1, ((-1.0, 1.0),) * 4)  # W, X, Y, Z
LOCATOR = StreamingService(0x0006, 2, ((-16000.0, 16000.0),) * 2)  # X, Y in metres
STREAMED = (QUATERNION, LOCATOR)


def quaternion_yaw(w: float, x: float, y: float, z: float) -> float:
    """Rotation about the vertical axis (radians, counter-clockwise positive)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def locator_to_odometry_pose(x_loc: float, y_loc: float, yaw: float) -> Pose2:
    """RVR locator (Y forward, X right) and yaw → REP-103 pose (x forward, y left)."""
    return Pose2(y_loc, -x_loc, wrap_angle(yaw))


class OdometryDecoder:
    """Streaming notifications → ``Odometry``, one per locator sample, with the latest yaw."""

    def __init__(self) -> None:
        self._yaw: float | None = None
        self.samples = 0
        self.invalid = 0

    def add(self, packet: RvrPacket, stamp: float) -> Odometry | None:
        if not packet.payload:
            self.invalid += 1
            return None
        token, status, data = packet.payload[0] & 0x0F, packet.payload[0] >> 4, packet.payload[1:]
        service = next((s for s in STREAMED if s.token == token), None)
        if service is None or status != 0:
            self.invalid += 1
            return None
        try:
            values = service.decode(data)
        except RvrError:
            self.invalid += 1
            return None
        if service is QUATERNION:
            self._yaw = quaternion_yaw(*values)
            return None
        if self._yaw is None:
            return None
        self.samples += 1
        return Odometry(stamp, locator_to_odometry_pose(values[0], values[1], self._yaw))
