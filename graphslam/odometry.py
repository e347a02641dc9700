"""Wheel-odometry buffer: the odometry pose at any scan stamp."""

from __future__ import annotations

import bisect
import math

from common.types import Odometry, Pose2


class OdometryBuffer:
    """Time-ordered odometry, interpolated at query stamps.

    Out-of-order samples are dropped (and counted); queries before the first or after
    the last sample return the nearest end, never an extrapolation.
    """

    def __init__(self, max_samples: int = 4096) -> None:
        self._stamps: list[float] = []
        self._poses: list[Pose2] = []
        self._max = max_samples
        self.dropped = 0

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, odom: Odometry) -> bool:
        """Keep ``odom``; False (and counted) when it is dropped."""
        p = odom.pose
        if not all(map(math.isfinite, (odom.stamp, p.x, p.y, p.theta))):
            self.dropped += 1
            return False
        if self._stamps and odom.stamp < self._stamps[-1]:
            self.dropped += 1
            return False
        self._stamps.append(odom.stamp)
        self._poses.append(p)
        if len(self._stamps) > self._max:
            drop = len(self._stamps) - self._max // 2
            del self._stamps[:drop], self._poses[:drop]
        return True

    def pose_at(self, stamp: float) -> Pose2 | None:
        if not self._stamps:
            return None
        i = bisect.bisect_left(self._stamps, stamp)
        if i == 0:
            return self._poses[0]
        if i >= len(self._stamps):
            return self._poses[-1]
        t0, t1 = self._stamps[i - 1], self._stamps[i]
        p0, p1 = self._poses[i - 1], self._poses[i]
        if t1 <= t0:
            return p1
        return p0.interpolate(p1, (stamp - t0) / (t1 - t0))
