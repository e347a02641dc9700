import math

import numpy as np

from common.types import Odometry, Pose2, Scan
from graphslam.slam import GraphSlam, SlamConfig
from tests.synthetic import drifting_odometry, loop_path, stream


def run(items, config=None, initial_pose=None):
    slam = GraphSlam(config or SlamConfig(), initial_pose=initial_pose or Pose2(0, 0, 0))
    for item in items:
        if isinstance(item, Scan):
            slam.add_scan(item)
        else:
            slam.add_odometry(item)
    slam.finish()
    return slam


def max_error(slam, truth):
    return max(p.distance(t) for (_, p), t in zip(slam.trajectory(), truth))


def test_drifted_loop_is_recovered_and_closed():
    truth = loop_path(steps=120)
    odom = drifting_odometry(truth, np.random.default_rng(1), bias=0.05, noise=0.02)
    assert max(o.distance(t) for o, t in zip(odom, truth)) > 0.5  # odometry alone is far off
    slam = run(stream(truth, odom), initial_pose=truth[0])
    assert len(slam.trajectory()) == len(truth)
    assert max_error(slam, truth) < 0.05
    assert slam.summary()["loop_closures"]["accepted"] >= 1
    assert slam.summary()["factors"]["scan_match"] > 0


def test_scan_matching_alone_carries_the_pose_without_odometry():
    truth = loop_path(steps=160)
    items = [i for i in stream(truth, truth) if isinstance(i, Scan)]
    slam = run(items, initial_pose=truth[0])
    assert max_error(slam, truth) < 0.1
    assert slam.counts["unconstrained_keyframes"] == 0


def test_known_initial_pose_anchors_the_map_frame():
    truth = loop_path(steps=60)
    slam = run(stream(truth, truth), initial_pose=truth[0])
    _, first = slam.trajectory()[0]
    assert first.distance(truth[0]) < 1e-6


def test_bad_scans_are_dropped_or_survived():
    truth = loop_path(steps=40)
    items = list(stream(truth, truth))
    scans = [i for i in items if isinstance(i, Scan)]
    broken = Scan(scans[5].stamp + 0.01, np.full(360, np.nan), -math.pi, 2 * math.pi / 360, 0.1, 30.0)
    late = Scan(scans[2].stamp, scans[2].ranges, -math.pi, 2 * math.pi / 360, 0.1, 30.0)
    items.insert(12, broken)
    items.insert(20, late)
    slam = GraphSlam(SlamConfig(), initial_pose=truth[0])
    dropped = 0
    for item in items:
        if isinstance(item, Odometry):
            slam.add_odometry(item)
        elif slam.add_scan(item) is None:
            dropped += 1
    assert dropped == 1 and slam.counts["scans_out_of_order"] == 1
    assert slam.counts["registration_fallbacks"] >= 1  # the all-NaN scan fell back to odometry
    assert slam.pose.distance(truth[-1]) < 0.05
