"""The robot's local map, re-rasterised from the engine's current keyframe estimates.

The map is drawn from the keyframes' scans or, with a ``spacing``, from every scan
that lies that far from the last one drawn, keyframe or not: the graph then needs
fewer keyframes than the map needs scans. A scan between keyframes is kept as its
motion from its keyframe, so it moves with that keyframe's estimate.

The swarm protocol asks for the local map every ``map_update_interval``. Re-casting
every scan each time would grow quadratically with the run, so new scans are
added to the existing grid and the grid is rebuilt from scratch only when the graph
has moved an already rasterised keyframe by more than ``rebuild_tolerance``
(typically after a loop closure).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from common.types import Pose2, Scan
from occupancy.grid import GridConfig, OccupancyGrid
from occupancy.map_image import MapImage

if TYPE_CHECKING:
    from node.swarm_node import PoseSource


class LocalMapper:
    def __init__(
        self, config: GridConfig, spacing: tuple[float, float] | None = None, rebuild_tolerance: float = 0.02,
        rotation_tolerance: float = 0.01,
    ) -> None:
        """``spacing``: [m, rad] between the scans drawn (None: the keyframes' scans)."""
        self.config = config
        self.spacing = spacing
        self.rebuild_tolerance = rebuild_tolerance
        self.rotation_tolerance = rotation_tolerance
        self._grid = OccupancyGrid(config)
        self._inserted = np.zeros((0, 3))  # poses the grid's keyframes were cast from
        self._scans: list[list[tuple[Pose2 | None, Scan]]] = []  # per keyframe: its scans drawn, motions from it (None: itself)
        self._inserted_of_last = 0  # how many of the last inserted keyframe's scans are in the grid
        self._last_drawn: Pose2 | None = None
        self.rebuilds = 0
        self.scans_between = 0

    def add_scan(self, slam: PoseSource, scan: Scan, pose: Pose2) -> None:
        """``scan``, which ``slam`` has just placed at ``pose``, is drawn if it made a keyframe (without a spacing)
        or lies the spacing from the last scan drawn (with one)."""
        made_keyframe = len(slam.keyframes) > len(self._scans)  # a scan makes at most one
        if made_keyframe:
            self._scans.append([])
        if self.spacing is None or self._last_drawn is None:
            drawn = made_keyframe
        else:
            step = self._last_drawn.between(pose)
            drawn = math.hypot(step.x, step.y) >= self.spacing[0] or abs(step.theta) >= self.spacing[1]
        if not drawn:
            return
        k = len(self._scans) - 1
        motion = None if made_keyframe else slam.keyframe_pose(k).between(pose)
        self._scans[k].append((motion, scan))
        self._last_drawn = pose
        self.scans_between += motion is not None

    def update(self, slam: PoseSource) -> MapImage | None:
        """The local map at the current keyframe estimates of ``slam`` (a ``GraphSlam`` or a ``DeadReckoning``), or
        None before the first scan drawn."""
        poses = slam.keyframe_pose_array()  # every keyframe, at every refresh: no Pose2 each
        n = len(self._inserted)
        if n:
            moved = poses[:n] - self._inserted
            dtheta = np.abs((moved[:, 2] + math.pi) % (2 * math.pi) - math.pi)
            if np.any(np.hypot(moved[:, 0], moved[:, 1]) > self.rebuild_tolerance) or np.any(dtheta > self.rotation_tolerance):
                self._grid = OccupancyGrid(self.config)
                n = 0
                self.rebuilds += 1
        for k in range(max(n - 1, 0), len(self._scans)):
            pose = Pose2(*poses[k].tolist())
            scans = self._scans[k]
            for motion, scan in scans[self._inserted_of_last if k == n - 1 else 0 :]:
                self._grid.insert_scan(pose if motion is None else pose.compose(motion), scan)
            self._inserted_of_last = len(scans)
        self._inserted = poses
        return None if self._grid.is_empty else self._grid.to_map_image()
