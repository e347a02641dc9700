"""The robot's local map, re-rasterised from the engine's current keyframe estimates.

The swarm protocol asks for the local map every ``map_update_interval``. Re-casting
every keyframe each time would grow quadratically with the run, so new keyframes are
added to the existing grid and the grid is rebuilt from scratch only when the graph
has moved an already rasterised keyframe by more than ``rebuild_tolerance``
(typically after a loop closure).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from common.types import Pose2
from occupancy.grid import GridConfig, OccupancyGrid
from occupancy.map_image import MapImage

if TYPE_CHECKING:
    from node.swarm_node import PoseSource


class LocalMapper:
    def __init__(self, config: GridConfig, rebuild_tolerance: float = 0.02, rotation_tolerance: float = 0.01) -> None:
        self.config = config
        self.rebuild_tolerance = rebuild_tolerance
        self.rotation_tolerance = rotation_tolerance
        self._grid = OccupancyGrid(config)
        self._inserted = np.zeros((0, 3))  # poses the grid's keyframes were cast from
        self.rebuilds = 0

    def update(self, slam: PoseSource) -> MapImage | None:
        """The local map from the keyframes of ``slam`` (a ``GraphSlam`` or a ``DeadReckoning``), or None
        before the first keyframe."""
        poses = slam.keyframe_pose_array()  # every keyframe, at every refresh: no Pose2 each
        n = len(self._inserted)
        if n:
            moved = poses[:n] - self._inserted
            dtheta = np.abs((moved[:, 2] + math.pi) % (2 * math.pi) - math.pi)
            if np.any(np.hypot(moved[:, 0], moved[:, 1]) > self.rebuild_tolerance) or np.any(dtheta > self.rotation_tolerance):
                self._grid = OccupancyGrid(self.config)
                n = 0
                self.rebuilds += 1
        for kf, (x, y, theta) in zip(slam.keyframes[n:], poses[n:].tolist()):
            self._grid.insert_scan(Pose2(x, y, theta), kf.scan)
        self._inserted = poses
        return None if self._grid.is_empty else self._grid.to_map_image()
