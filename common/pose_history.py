"""Stamped poses of one robot, interpolated between samples: a peer's shared poses, a robot's own odometry."""

from __future__ import annotations

import bisect

from common.types import Pose2


class PoseHistory:
    """The last ``max_len`` stamped poses of one robot, interpolated at any bracketed stamp."""

    def __init__(self, max_len: int, max_gap: float) -> None:
        self.max_len, self.max_gap = max_len, max_gap
        self._stamps: list[float] = []
        self._poses: list[Pose2] = []

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp: float, pose: Pose2) -> None:
        """Insert in stamp order (a late pose slots in; a repeated stamp replaces)."""
        i = bisect.bisect_left(self._stamps, stamp)
        if i < len(self._stamps) and self._stamps[i] == stamp:
            self._poses[i] = pose
            return
        self._stamps.insert(i, stamp)
        self._poses.insert(i, pose)
        if len(self._stamps) > self.max_len:
            del self._stamps[0], self._poses[0]

    @property
    def latest(self) -> tuple[float, Pose2] | None:
        return (self._stamps[-1], self._poses[-1]) if self._stamps else None

    def at(self, stamp: float) -> Pose2 | None:
        """The pose at ``stamp``, linear between the bracketing poses (heading wrapped); None when
        no two poses at most ``max_gap`` apart bracket it."""
        i = bisect.bisect_left(self._stamps, stamp)
        if i < len(self._stamps) and self._stamps[i] == stamp:
            return self._poses[i]
        if i == 0 or i == len(self._stamps):
            return None
        t0, t1 = self._stamps[i - 1], self._stamps[i]
        if t1 - t0 > self.max_gap:
            return None
        return self._poses[i - 1].interpolate(self._poses[i], (stamp - t0) / (t1 - t0))
