"""Pose-graph SLAM for planar robots: log readers, KISS-ICP front end, GTSAM back end."""

from common.types import Odometry, Pose2, Scan

__all__ = ["Odometry", "Pose2", "Scan"]
