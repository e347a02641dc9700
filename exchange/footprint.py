"""Where a map lies in the world, and whether a received one can belong to this swarm.

A peer's map is placed by its header alone (origin, resolution, size), and
every merge allocates the union canvas of what the robot holds and what
arrived. A map that is finite but absurd (an origin 1e6 m away, a resolution
of 1e-3 m or 1e308 m) would make that canvas gigabytes or overflow; it is
refused from its header, before it is decompressed (``bad_geometry``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from occupancy import MapImage


@dataclass(frozen=True)
class Footprint:
    """A map's world bounds and cell size."""

    resolution: float
    x_min: float
    y_min: float
    x_max: float
    y_max: float

    @classmethod
    def of(cls, image: MapImage) -> Footprint:
        return cls(image.resolution, *image.extent)

    @classmethod
    def declared(cls, resolution: float, origin_x: float, origin_y: float, width: int, height: int) -> Footprint:
        return cls(resolution, origin_x, origin_y, origin_x + width * resolution, origin_y + height * resolution)


def union_cells(footprints: list[Footprint]) -> int:
    """Cells of the union canvas of the footprints (``occupancy.canvas.union_canvas``, without allocating it)."""
    resolution = min(f.resolution for f in footprints)
    width = math.ceil((max(f.x_max for f in footprints) - min(f.x_min for f in footprints)) / resolution - 1e-9)
    height = math.ceil((max(f.y_max for f in footprints) - min(f.y_min for f in footprints)) / resolution - 1e-9)
    return max(1, width) * max(1, height)


def geometry_refusal(
    received: Footprint, held: list[Footprint], resolution: float, world_bound: float, max_cells: int
) -> str | None:
    """Why ``received`` cannot be merged with the ``held`` maps, or None.

    It must have the receiver's cell size, lie within ``world_bound`` metres of
    the world origin on both axes, and the union canvas with what the robot
    holds must have at most ``max_cells`` cells.
    """
    if not math.isclose(received.resolution, resolution, rel_tol=1e-9):
        return f"resolution {received.resolution} m, this swarm's grid has {resolution} m"
    corners = (received.x_min, received.y_min, received.x_max, received.y_max)
    if not all(math.isfinite(c) and abs(c) <= world_bound for c in corners):
        return f"extent {corners} beyond the world bound of {world_bound} m"
    cells = union_cells([received, *held])
    if cells > max_cells:
        return f"union canvas of {cells} cells over the budget of {max_cells}"
    return None
