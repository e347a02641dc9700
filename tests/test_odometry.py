import math

from common.types import Odometry, Pose2
from graphslam.odometry import OdometryBuffer


def test_interpolates_between_samples_including_angle_wrap():
    buf = OdometryBuffer()
    buf.add(Odometry(0.0, Pose2(0.0, 0.0, math.pi - 0.1)))
    buf.add(Odometry(1.0, Pose2(1.0, 2.0, -math.pi + 0.1)))
    p = buf.pose_at(0.5)
    assert (p.x, p.y) == (0.5, 1.0)
    assert abs(abs(p.theta) - math.pi) < 1e-9  # through ±pi, not through 0


def test_clamps_outside_the_samples_and_drops_bad_ones():
    buf = OdometryBuffer()
    assert buf.pose_at(1.0) is None
    buf.add(Odometry(1.0, Pose2(1.0, 0.0, 0.0)))
    buf.add(Odometry(0.5, Pose2(9.0, 9.0, 0.0)))  # out of order
    buf.add(Odometry(2.0, Pose2(float("nan"), 0.0, 0.0)))  # not finite
    assert buf.dropped == 2
    assert buf.pose_at(0.0) == Pose2(1.0, 0.0, 0.0)
    assert buf.pose_at(5.0) == Pose2(1.0, 0.0, 0.0)
