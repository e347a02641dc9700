import math

import numpy as np

from common.geometry import rectangle
from sim.arena import Arena
from sim.camera import CameraConfig, in_view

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
