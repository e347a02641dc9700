"""The fakes' world: walls as 2-D segments, and the distance along a ray to the nearest one."""

from __future__ import annotations

import math

import numpy as np

from common.raycast import Fan, Occluders, cast_fans
from common.types import Pose2

_ONE_BEAM = Fan(0.0, 1.0, 1)  # one ray straight along each origin's heading


class SegmentWorld:
    """Walls as 2-D segments; ``ranges`` casts rays against all of them at once."""

    def __init__(self, segments: np.ndarray) -> None:
        self.segments = np.asarray(segments, dtype=float).reshape(-1, 4)
        self._occluders = Occluders.walls(self.segments)

    @staticmethod
    def room_with_box(width: float = 6.0, height: float = 4.0) -> SegmentWorld:
        w, h = width / 2, height / 2
        corners = [(-w, -h), (w, -h), (w, h), (-w, h)]
        walls = [(*corners[i], *corners[(i + 1) % 4]) for i in range(4)]
        box = [(1.0, 0.5), (1.6, 0.5), (1.6, 1.1), (1.0, 1.1)]
        walls += [(*box[i], *box[(i + 1) % 4]) for i in range(4)]
        return SegmentWorld(np.array(walls))

    def ranges(self, origin: Pose2, angles: np.ndarray) -> np.ndarray:
        """Distance along world-frame ``angles`` from ``origin`` to the nearest wall (inf: none)."""
        headings = np.asarray(angles, dtype=float).reshape(-1)
        origins = np.tile((origin.x, origin.y), (len(headings), 1))
        return cast_fans(origins, headings, _ONE_BEAM, self._occluders, math.inf)[:, 0]
