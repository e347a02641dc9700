"""Arenas: free space as rooms minus obstacles, its walls, and the queries the simulated robots make.

An arena is a union of *rooms* (closed polygons whose inside is free space,
e.g. two hexagons and the rectangle of the passage between them) minus
*obstacles* (closed polygons whose inside is solid). Its walls are the boundary
of that free space as line segments ``(x0, y0, x1, y1)``. The polygon helpers
live in ``common.geometry`` and the ray casting in ``common.raycast``.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from common.geometry import (
    GeometryError,
    point_segment_distances,
    points_in_polygon,
    polygon_edges,
    segments_cross,
    union_boundary,
)
from common.raycast import Fan, Occluders, cast_fans
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage


class ArenaError(GeometryError):
    """An arena that cannot be built (degenerate polygon, no free space...)."""


class Arena:
    """Free space (rooms minus obstacles), its walls, and queries against them."""

    def __init__(self, rooms: Sequence[np.ndarray], obstacles: Sequence[np.ndarray] = ()) -> None:
        if not rooms:
            raise ArenaError("an arena needs at least one room")
        self.rooms = tuple(_ring(r, "room") for r in rooms)
        self.obstacles = tuple(_ring(o, "obstacle") for o in obstacles)
        outer = union_boundary(self.rooms)
        inner = np.vstack([polygon_edges(o) for o in self.obstacles]) if self.obstacles else np.empty((0, 4))
        if len(inner):
            # an obstacle reaching through a wall only adds walls where it faces free space
            mids = (inner[:, :2] + inner[:, 2:]) / 2.0
            inner = inner[self._inside_rooms(mids)]
        self.walls = np.vstack((outer, inner))
        self.occluders = Occluders.walls(self.walls)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the rooms."""
        v = np.vstack(self.rooms)
        return float(v[:, 0].min()), float(v[:, 1].min()), float(v[:, 0].max()), float(v[:, 1].max())

    def _inside_rooms(self, points: np.ndarray) -> np.ndarray:
        inside = np.zeros(len(points), bool)
        for room in self.rooms:
            inside |= points_in_polygon(points, room)
        return inside

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each ``(N, 2)`` point is in free space."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        free = self._inside_rooms(p)
        for obstacle in self.obstacles:
            free &= ~points_in_polygon(p, obstacle)
        return free

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest wall."""
        return point_segment_distances(points, self.walls).min(axis=1)

    def disc_collides(self, centres: np.ndarray, radius: float) -> np.ndarray:
        """Whether a disc of ``radius`` at each centre leaves free space or touches a wall."""
        centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        return ~self.contains(centres) | (self.clearance(centres) < radius)

    def disc_move_blocked(self, starts: np.ndarray, ends: np.ndarray, radius: float) -> np.ndarray:
        """Whether discs that sit clear in free space at ``starts`` cannot move straight to ``ends``.

        Blocked when the disc would touch a wall at the end or its centre's path
        crosses one; otherwise the end is in the same free region as the start.
        A point's distance to the walls changes no faster than the point moves, so
        a path that ends ``radius`` clear of every wall after less than ``radius / 2``
        stays at least ``radius / 2`` clear all along: only longer moves are checked
        for a crossing (a simulated step moves a few centimetres).
        """
        blocked = self.clearance(ends) < radius
        far = ~blocked & (np.hypot(ends[:, 0] - starts[:, 0], ends[:, 1] - starts[:, 1]) >= radius / 2)
        if far.any():
            blocked[far] = ~self.line_of_sight(starts[far], ends[far])
        return blocked

    def line_of_sight(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether no wall crosses the straight line between ``a[n]`` and ``b[n]``."""
        return ~segments_cross(a, b, self.walls).any(axis=1)

    def cast(self, origins: np.ndarray, headings: np.ndarray, fan: Fan, max_range: float) -> np.ndarray:
        """Fan ranges against the walls only (see :func:`cast_fans` to include robot bodies)."""
        return cast_fans(origins, headings, fan, self.occluders, max_range)

    def truth_map(self, resolution: float, margin: float = 0.25) -> MapImage:
        """The true map: free space FREE, walls OCCUPIED (one cell wide), all else UNKNOWN.

        A cell is free when its centre is in free space; wall cells are the
        cells the wall segments pass through, drawn last so they win.
        """
        if not resolution > 0:
            raise ArenaError(f"resolution must be positive, got {resolution}")
        x0, y0, x1, y1 = self.bounds
        image = MapImage.blank(x0 - margin, y0 - margin, x1 + margin, y1 + margin, resolution, UNKNOWN)
        rows, cols = np.mgrid[0 : image.height, 0 : image.width]
        cx, cy = image.cell_to_world(rows.ravel(), cols.ravel())
        pixels = image.pixels
        pixels.reshape(-1)[self.contains(np.column_stack((cx, cy)))] = FREE
        shift = 8  # cv2 fixed-point sub-pixel bits
        scale = float(1 << shift)
        for x_a, y_a, x_b, y_b in self.walls:
            pa = _to_pixel(image, x_a, y_a, scale)
            pb = _to_pixel(image, x_b, y_b, scale)
            cv2.line(pixels, pa, pb, OCCUPIED, thickness=1, lineType=cv2.LINE_8, shift=shift)
        return image


def _to_pixel(image: MapImage, x: float, y: float, scale: float) -> tuple[int, int]:
    """World point → cv2 fixed-point (column, row); pixel centres sit at integer coordinates."""
    col = (x - image.origin_x) / image.resolution - 0.5
    row = image.height - 0.5 - (y - image.origin_y) / image.resolution
    return int(round(col * scale)), int(round(row * scale))


def _ring(vertices: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.isfinite(v).all():
        raise ArenaError(f"a {what} needs >= 3 finite (x, y) vertices, got shape {v.shape}")
    area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    if abs(area) < 1e-12:
        raise ArenaError(f"degenerate {what} polygon (zero area)")
    return v
