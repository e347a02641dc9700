import numpy as np

from common.types import Scan
from graphslam.slam import GraphSlam, SlamConfig
from node.local_map import LocalMapper
from occupancy import FREE, OCCUPIED
from occupancy.grid import GridConfig, rasterise
from tests.synthetic import drifting_odometry, loop_path, stream


def feed(slam, items):
    for item in items:
        (slam.add_scan if isinstance(item, Scan) else slam.add_odometry)(item)


def test_incremental_map_equals_a_full_rebuild_and_rebuilds_after_loop_closure():
    truth = loop_path(steps=120)
    odom = drifting_odometry(truth, np.random.default_rng(2), bias=0.05, noise=0.02)
    items = list(stream(truth, odom))
    slam = GraphSlam(SlamConfig(), initial_pose=truth[0])
    # a tolerance below the loop closures' corrections, so that they force rebuilds
    mapper = LocalMapper(GridConfig(max_usable_range=4.0), rebuild_tolerance=0.002, rotation_tolerance=0.001)
    assert mapper.update(slam) is None
    for chunk in range(0, len(items), 20):
        feed(slam, items[chunk : chunk + 20])
        local = mapper.update(slam)
    assert slam.loop_closures and mapper.rebuilds >= 1
    full = rasterise(slam.keyframe_poses(), [kf.scan for kf in slam.keyframes], GridConfig(max_usable_range=4.0))
    assert local.pixels.shape == full.pixels.shape and (local.origin_x, local.origin_y) == (full.origin_x, full.origin_y)
    assert np.mean(local.pixels != full.pixels) < 0.002
    assert local.value_at(0.0, 0.0) == FREE
    assert OCCUPIED in (local.value_at(4.98, 0.0), local.value_at(5.02, 0.0))
