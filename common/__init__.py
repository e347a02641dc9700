"""The bottom layer: plain data types and helpers every other package shares (no project imports)."""

from common.types import Odometry, Pose2, Scan

__all__ = ["Odometry", "Pose2", "Scan"]
