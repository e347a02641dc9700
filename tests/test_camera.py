import math

import numpy as np

from common.geometry import rectangle
from sim.arena import Arena
from sim.camera import CameraConfig, in_view, sight

# a 4 x 4 m room with a 0.4 m wide block in the middle
ARENA = Arena([rectangle((0.0, 0.0), (4.0, 4.0))], [rectangle((0.0, 0.0), (0.4, 0.4))])


def test_sees_through_free_space_but_not_through_walls():
    poses = np.array([[-0.5, 1.0, 0.0], [0.4, 1.0, math.pi], [0.5, 0.1, 0.0]])
    seen = in_view(CameraConfig(range=1.0), ARENA, poses)
    assert seen[0, 1] and seen[1, 0]  # 0.9 m apart above the block
    assert seen[1, 2] and seen[2, 1]
    behind_block = in_view(CameraConfig(range=1.0), ARENA, np.array([[-0.45, 0.0, 0.0], [0.45, 0.0, 0.0]]))
    assert not behind_block.any()  # 0.9 m apart, the block between them


def test_range_and_field_of_view_limit_what_is_seen():
    poses = np.array([[-1.5, -1.5, 0.0], [-0.9, -1.5, 0.0], [-1.5, -0.4, 0.0]])
    omni = in_view(CameraConfig(range=1.0), ARENA, poses)
    assert omni[0, 1] and not omni[0, 2]  # 0.6 m vs 1.1 m away
    forward = in_view(CameraConfig(range=1.0, fov=math.radians(70)), ARENA, poses)
    assert forward[0, 1] and not forward[1, 0]  # robot 0 is behind robot 1
    assert not np.diag(omni).any()


def test_sightings_report_range_and_bearing_with_the_configured_noise():
    poses = np.array([[-1.0, -1.0, math.pi / 2], [-0.4, -1.0, 0.0]])  # robot 1 is 0.6 m on robot 0's right
    config = CameraConfig(range=1.0, range_sigma=0.02, bearing_sigma=0.02)
    seen = in_view(config, ARENA, poses)
    rng = np.random.default_rng(0)
    sightings = [s for _ in range(400) for s in sight(config, seen, poses, np.array([0, 1]), 1.5, rng)[0]]
    assert len(sightings) == 400 and {(s.robot_id, s.stamp) for s in sightings} == {(1, 1.5)}
    ranges, bearings = np.array([s.range for s in sightings]), np.array([s.bearing for s in sightings])
    assert abs(ranges.mean() - 0.6) < 0.005 and abs(ranges.std() - 0.02) < 0.004
    assert abs(bearings.mean() + math.pi / 2) < 0.005 and abs(bearings.std() - 0.02) < 0.004


def test_a_misidentifying_camera_names_another_robot_at_its_rate_never_itself():
    poses = np.array([[-1.0, -1.0, 0.0], [-0.4, -1.0, 0.0], [-1.6, -1.0, 0.0], [-1.0, -0.4, 0.0]])
    config = CameraConfig(range=1.0, misidentify=0.25)
    seen = in_view(config, ARENA, poses)
    rng = np.random.default_rng(1)
    named, truth = [], []
    for _ in range(200):
        for k, row in enumerate(sight(config, seen, poses, np.arange(4), 0.0, rng)):
            named += [(k, s.robot_id) for s in row]
            truth += list(np.flatnonzero(seen[k]))
    assert all(who != k for k, who in named)
    wrong = np.mean([who != j for (_, who), j in zip(named, truth)])
    assert 0.2 < wrong < 0.3
