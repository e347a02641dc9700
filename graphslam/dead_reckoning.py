"""Raw wheel odometry as a pose source: the baseline that SLAM has to beat.

``DeadReckoning`` offers the part of :class:`graphslam.slam.GraphSlam` that the
swarm pipeline uses (odometry and scans in, ``pose``, keyframes for the local
map, ``trajectory()``, ``summary()``), with every pose taken from the wheel
odometry composed onto the known initial pose: no scan matching, no graph, no
loop closures. Keyframes follow the same distance/rotation rule as the SLAM
front end, so a local map built from them differs from SLAM's only by the poses.
"""

from __future__ import annotations

import math

import numpy as np

from common.types import Odometry, Pose2, Scan
from graphslam.odometry import OdometryBuffer
from graphslam.slam import FrontendConfig, Keyframe

_NO_POINTS = np.zeros((0, 2))


class DeadReckoning:
    def __init__(self, config: FrontendConfig | None = None, initial_pose: Pose2 = Pose2(0.0, 0.0, 0.0)) -> None:
        self.config = config or FrontendConfig()
        self.initial_pose = initial_pose
        self._odometry = OdometryBuffer()
        self._origin: Pose2 | None = None  # odometry reading at the first scan
        self.keyframes: list[Keyframe] = []
        self._kf_poses: list[Pose2] = []
        self._trajectory: list[tuple[float, Pose2]] = []
        self._last_stamp = -math.inf
        self.scans_out_of_order = 0
        self.scans_without_odometry = 0

    def add_odometry(self, odom: Odometry) -> None:
        self._odometry.add(odom)

    def add_scan(self, scan: Scan) -> Pose2 | None:
        """The odometry pose at the scan's stamp, or None before any odometry (the scan is dropped)."""
        if not math.isfinite(scan.stamp) or scan.stamp < self._last_stamp:
            self.scans_out_of_order += 1
            return None
        odom = self._odometry.pose_at(scan.stamp)
        if odom is None:
            self.scans_without_odometry += 1
            return None
        self._last_stamp = scan.stamp
        if self._origin is None:
            self._origin = odom
        pose = self.initial_pose.compose(self._origin.between(odom))
        self._trajectory.append((scan.stamp, pose))
        if self._is_keyframe(pose):
            # the raw wheels, uncorrected: this is the baseline without SLAM
            self.keyframes.append(Keyframe(len(self.keyframes), scan.stamp, scan, _NO_POINTS, odom, raw_odometry=odom))
            self._kf_poses.append(pose)
        return pose

    def _is_keyframe(self, pose: Pose2) -> bool:
        if not self._kf_poses:
            return True
        return self.config.keyframe_due(self._kf_poses[-1].between(pose))

    @property
    def pose(self) -> Pose2:
        return self._trajectory[-1][1] if self._trajectory else self.initial_pose

    def keyframe_pose(self, k: int) -> Pose2:
        return self._kf_poses[k]

    def keyframe_poses(self) -> list[Pose2]:
        return list(self._kf_poses)

    def keyframe_pose_array(self) -> np.ndarray:
        return np.array([(p.x, p.y, p.theta) for p in self._kf_poses]).reshape(-1, 3)

    def pose_covariance(self) -> None:
        """Raw odometry has no estimate of its own uncertainty."""
        return None

    def trajectory(self) -> list[tuple[float, Pose2]]:
        return list(self._trajectory)

    def finish(self) -> None:
        """Nothing to optimise."""

    def summary(self) -> dict:
        return {
            "pose_source": "odometry",
            "scans": len(self._trajectory),
            "scans_out_of_order": self.scans_out_of_order,
            "scans_without_odometry": self.scans_without_odometry,
            "keyframes": len(self.keyframes),
        }
