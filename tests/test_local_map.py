import numpy as np

from common.types import Pose2, Scan
from graphslam.slam import FrontendConfig, GraphSlam, SlamConfig
from node.local_map import LocalMapper
from occupancy import FREE, OCCUPIED, UNKNOWN
from occupancy.grid import GridConfig, rasterise
from tests.synthetic import drifting_odometry, loop_path, stream


def feed(slam, items, *mappers):
    """``items`` into ``slam``, each scan it places handed to ``mappers`` as the swarm node does."""
    for item in items:
        if isinstance(item, Scan):
            pose = slam.add_scan(item)
            for mapper in mappers:
                mapper.add_scan(slam, item, pose)
        else:
            slam.add_odometry(item)


def drifting_loop():
    truth = loop_path(steps=120)  # 0.14 m a step
    odom = drifting_odometry(truth, np.random.default_rng(2), bias=0.05, noise=0.02)
    return truth, list(stream(truth, odom))


def test_incremental_map_equals_a_full_rebuild_and_rebuilds_after_loop_closure():
    truth, items = drifting_loop()
    slam = GraphSlam(SlamConfig(), initial_pose=truth[0])
    # a tolerance below the loop closures' corrections, so that they force rebuilds
    mapper = LocalMapper(GridConfig(max_usable_range=4.0), rebuild_tolerance=0.002, rotation_tolerance=0.001)
    assert mapper.update(slam) is None
    for chunk in range(0, len(items), 20):
        feed(slam, items[chunk : chunk + 20], mapper)
        local = mapper.update(slam)
    assert slam.loop_closures and mapper.rebuilds >= 1 and mapper.scans_between == 0
    full = rasterise(slam.keyframe_poses(), [kf.scan for kf in slam.keyframes], GridConfig(max_usable_range=4.0))
    assert local.pixels.shape == full.pixels.shape and (local.origin_x, local.origin_y) == (full.origin_x, full.origin_y)
    assert np.mean(local.pixels != full.pixels) < 0.002
    assert local.value_at(0.0, 0.0) == FREE
    assert OCCUPIED in (local.value_at(4.98, 0.0), local.value_at(5.02, 0.0))


def test_scans_between_sparse_keyframes_fill_the_map_and_follow_their_keyframes():
    truth, items = drifting_loop()
    slam = GraphSlam(SlamConfig(frontend=FrontendConfig(keyframe_distance=1.0, keyframe_rotation=1.0)), initial_pose=truth[0])
    # a cell is free once about four scans saw it: the keyframes, 1 m apart, leave gaps between them
    grid = GridConfig(max_usable_range=1.0)
    # rebuilt whenever the loop closure moves a keyframe at all
    spaced = LocalMapper(grid, spacing=(0.25, 0.25), rebuild_tolerance=1e-6, rotation_tolerance=1e-7)
    drawn_once = LocalMapper(grid, spacing=(0.25, 0.25))
    keyframes_only = LocalMapper(grid)
    for chunk in range(0, len(items), 20):
        feed(slam, items[chunk : chunk + 20], spaced, drawn_once, keyframes_only)
        local = spaced.update(slam)
    assert slam.loop_closures and spaced.rebuilds >= 1
    # every second step (0.28 m) is drawn, about two of them between two keyframes
    assert spaced.scans_between >= 2 * (len(slam.keyframes) - 1)
    # after the rebuilds, the same map as all scans drawn once at the final estimates
    full = drawn_once.update(slam)
    assert local.pixels.shape == full.pixels.shape and np.mean(local.pixels != full.pixels) < 0.002
    # where the robot was midway between two keyframes, only the scans between them saw
    stamps = np.array([kf.stamp for kf in slam.keyframes])
    sparse = keyframes_only.update(slam)
    midway = [
        truth[i] for i in range(len(truth))
        if np.min(np.abs(stamps - (100.0 + 0.2 * i))) >= 0.6  # 3 steps, 0.42 m, from either keyframe
    ]
    assert len(midway) >= 5
    for pose in midway:
        assert local.value_at(pose.x, pose.y) == FREE
        assert sparse.value_at(pose.x, pose.y) == UNKNOWN


class KeyframePoses:
    """The part of a pose source the local map reads, with keyframe estimates set by hand."""

    def __init__(self, *poses):
        self.poses = list(poses)
        self.keyframes = [object() for _ in poses]

    def keyframe_pose(self, k):
        return self.poses[k]

    def keyframe_pose_array(self):
        return np.array([(p.x, p.y, p.theta) for p in self.poses]).reshape(-1, 3)


def test_a_scan_between_keyframes_moves_with_its_keyframes_estimate():
    ahead = Scan(0.0, np.array([0.5]), 0.0, 0.01, 0.1, 10.0)  # one beam: a hit 0.5 m ahead
    source = KeyframePoses(Pose2(0.0, 0.0, 0.0))
    mapper = LocalMapper(GridConfig(), spacing=(0.25, 0.25))
    mapper.add_scan(source, ahead, Pose2(0.0, 0.0, 0.0))  # made keyframe 0
    mapper.add_scan(source, ahead, Pose2(1.0, 0.0, 0.0))  # 1 m on: drawn
    mapper.add_scan(source, ahead, Pose2(1.1, 0.0, 0.0))  # 0.1 m from the last drawn: not
    assert mapper.scans_between == 1
    local = mapper.update(source)
    assert local.value_at(0.5, 0.0) == OCCUPIED and local.value_at(1.5, 0.0) == OCCUPIED
    assert local.value_at(1.6, 0.0) == UNKNOWN

    source.poses[0] = Pose2(0.0, 0.0, np.pi / 2)  # the graph turns keyframe 0 by 90°
    local = mapper.update(source)
    assert mapper.rebuilds == 1
    assert local.value_at(0.0, 0.5) == OCCUPIED and local.value_at(0.0, 1.5) == OCCUPIED
    assert local.value_at(1.5, 0.0) != OCCUPIED
