"""Planar trajectories as TUM text files (``stamp x y z qx qy qz qw``), as ``evo`` reads them."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from common.files import write_text
from common.types import Pose2

TUM_HEADER = "# stamp x y z qx qy qz qw"


class TrajectoryError(ValueError):
    """A TUM file that cannot be read; the message is one line naming the file."""


class Trajectory(NamedTuple):
    """Stamped planar poses: ``stamps`` (N,) seconds, ``poses`` (N, 3) rows of ``x, y, theta``.

    A tuple, so ``stamps, poses = read_tum(path)`` works.
    """

    stamps: np.ndarray
    poses: np.ndarray

    def pose(self, i: int) -> Pose2:
        x, y, theta = self.poses[i]
        return Pose2(float(x), float(y), float(theta))

    def pairs(self) -> list[tuple[float, Pose2]]:
        """``(stamp, Pose2)`` per pose, as ``write_tum`` takes them."""
        return [(float(s), self.pose(i)) for i, s in enumerate(self.stamps)]


def yaw_from_quaternion(qx, qy, qz, qw):
    """Rotation about z of a quaternion (the ZYX Euler yaw); scalars or arrays, any norm."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)


def write_tum(path: str | Path, stamps_and_poses: Iterable[tuple[float, Pose2]]) -> int:
    """Write ``(stamp, Pose2)`` pairs as TUM lines (z = 0, rotation about z), atomically; returns the count."""
    lines = [TUM_HEADER]
    for stamp, pose in stamps_and_poses:
        half = 0.5 * pose.theta
        lines.append(
            f"{stamp:.9f} {pose.x:.6f} {pose.y:.6f} 0 0 0 {math.sin(half):.9f} {math.cos(half):.9f}"
        )
    write_text(path, "\n".join(lines) + "\n")
    return len(lines) - 1


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM file into a planar ``Trajectory`` (z, roll and pitch are dropped).

    ``#`` comments and blank lines are skipped; anything else that is not eight
    numbers raises ``TrajectoryError`` with the line number.
    """
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as err:
        raise TrajectoryError(f"{path}: {err.strerror or err}") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        try:
            values = [float(f) for f in fields]
        except ValueError:
            values = []
        if len(values) != 8 or not all(math.isfinite(v) for v in values):
            raise TrajectoryError(f"{path}:{number}: expected 8 numbers 'stamp x y z qx qy qz qw'")
        rows.append(values)
    if not rows:
        raise TrajectoryError(f"{path}: no poses")
    data = np.array(rows)
    theta = yaw_from_quaternion(data[:, 4], data[:, 5], data[:, 6], data[:, 7])
    return Trajectory(data[:, 0].copy(), np.column_stack((data[:, 1], data[:, 2], theta)))
