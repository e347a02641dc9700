"""Plain data types shared by every package (sources, SLAM, occupancy, protocol).

Units and frames follow REP-103/105: metres, radians, x forward, y left,
angles counter-clockwise positive. A scan's beam ``i`` points at
``angle_min + i * angle_increment`` in the robot frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap_angle(theta: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, slots=True)
class Pose2:
    x: float
    y: float
    theta: float

    def compose(self, other: Pose2) -> Pose2:
        """``self ⊕ other``: ``other`` expressed in ``self``'s frame, mapped to the world."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.theta + other.theta),
        )

    def inverse(self) -> Pose2:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2(-c * self.x - s * self.y, s * self.x - c * self.y, wrap_angle(-self.theta))

    def interpolate(self, other: Pose2, fraction: float) -> Pose2:
        """The pose ``fraction`` of the way to ``other``: linear in x and y, the heading along the shorter arc."""
        return Pose2(
            self.x + fraction * (other.x - self.x),
            self.y + fraction * (other.y - self.y),
            wrap_angle(self.theta + fraction * wrap_angle(other.theta - self.theta)),
        )

    def between(self, other: Pose2) -> Pose2:
        """``self⁻¹ ⊕ other``: the motion from ``self`` to ``other`` in ``self``'s frame."""
        return self.inverse().compose(other)

    def distance(self, other: Pose2) -> float:
        return math.hypot(other.x - self.x, other.y - self.y)

    def matrix(self) -> np.ndarray:
        """Homogeneous 3×3 transform."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    def transform_points(self, points: np.ndarray) -> np.ndarray:
        """Map N×2 points from this pose's frame to the parent frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        rot = np.array([[c, -s], [s, c]])
        return points @ rot.T + np.array([self.x, self.y])

    @staticmethod
    def parse(text: str) -> Pose2:
        """Parse ``"x,y,theta"`` (command-line form)."""
        parts = [p for p in text.replace(" ", ",").split(",") if p]
        if len(parts) != 3:
            raise ValueError(f"expected X,Y,THETA, got {text!r}")
        try:
            x, y, theta = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"expected X,Y,THETA as three numbers (metres, metres, radians), got {text!r}") from None
        return Pose2(x, y, theta)


@dataclass(frozen=True, slots=True)
class Odometry:
    """Wheel odometry: the robot's pose in its odometry frame at ``stamp`` (seconds)."""

    stamp: float
    pose: Pose2


@dataclass(frozen=True, slots=True, eq=False)
class Scan:
    """One planar lidar sweep, the fields of ``sensor_msgs/LaserScan`` that matter.

    ``ranges`` is a float array; NaN, inf, 0 and values outside
    ``[range_min, range_max)`` mean "no return" and are dropped by ``points``.
    """

    stamp: float
    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float

    @property
    def angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))

    def valid_mask(self, max_range: float | None = None) -> np.ndarray:
        """Beams with a usable return (below ``max_range`` too, when given)."""
        r = np.asarray(self.ranges, dtype=float)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(r) & (r > 0.0) & (r >= self.range_min) & (r < self.range_max)
            if max_range is not None:
                ok &= r < max_range
        return ok

    def points(self, max_range: float | None = None) -> np.ndarray:
        """Valid returns as N×2 points in the sensor frame."""
        ok = self.valid_mask(max_range)
        r = np.asarray(self.ranges, dtype=float)[ok]
        a = self.angles[ok]
        return np.column_stack((r * np.cos(a), r * np.sin(a)))


@dataclass(frozen=True, slots=True)
class Sighting:
    """Another robot seen by the observer's camera: where its LEDs are, in the observer's body frame.

    ``robot_id`` is who the camera takes it to be (None: it cannot tell);
    ``confidence`` in (0, 1] weighs the sighting (1: a clean detection).
    """

    stamp: float
    robot_id: int | None
    range: float  # metres from the observer's centre
    bearing: float  # radians, counter-clockwise from the observer's heading
    confidence: float = 1.0

    def position(self) -> np.ndarray:
        """The seen robot's position in the observer's body frame."""
        return np.array([self.range * math.cos(self.bearing), self.range * math.sin(self.bearing)])
