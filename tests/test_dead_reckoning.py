import numpy as np
import pytest

from common.types import Odometry, Pose2, Scan
from graphslam.dead_reckoning import DeadReckoning
from graphslam.slam import FrontendConfig


def _scan(stamp):
    return Scan(stamp, np.ones(8), -np.pi, np.pi / 4, 0.1, 10.0)


def test_poses_are_the_odometry_composed_onto_the_initial_pose_and_keyframes_follow_the_frontend_rule():
    source = DeadReckoning(FrontendConfig(keyframe_distance=0.25), Pose2(1.0, 2.0, np.pi / 2))
    for k in range(11):
        source.add_odometry(Odometry(0.1 * k, Pose2(5.0 + 0.1 * k, 0.0, 0.0)))  # odometry frame: 0.1 m per step along x
        source.add_scan(_scan(0.1 * k))
    pose = source.pose
    assert (pose.x, pose.y, pose.theta) == pytest.approx((1.0, 3.0, np.pi / 2))  # world: along +y
    assert len(source.keyframes) == 4  # at 0, 0.3, 0.6, 0.9 m
    assert len(source.trajectory()) == 11 and source.summary()["keyframes"] == 4
    np.testing.assert_allclose(source.keyframe_pose_array(), [(1.0, 2.0 + 0.3 * k, np.pi / 2) for k in range(4)], atol=1e-12)


def test_scans_before_odometry_or_out_of_order_are_dropped_and_counted():
    source = DeadReckoning()
    assert source.add_scan(_scan(0.0)) is None
    source.add_odometry(Odometry(0.0, Pose2(0.0, 0.0, 0.0)))
    assert source.add_scan(_scan(1.0)) is not None
    assert source.add_scan(_scan(0.5)) is None
    assert source.summary()["scans_without_odometry"] == 1 and source.summary()["scans_out_of_order"] == 1
