"""Occupancy grids: map_server images, log-odds rasterisation, rendering, map metrics."""

from occupancy.grid import GridConfig, GridError, OccupancyGrid, rasterise
from occupancy.map_image import FREE, OCCUPIED, UNKNOWN, MapFormatError, MapImage
from occupancy.render import Marker, RenderError, fit_scale, render_map, render_png, trajectory_colours

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "GridConfig",
    "GridError",
    "MapFormatError",
    "MapImage",
    "Marker",
    "OccupancyGrid",
    "RenderError",
    "fit_scale",
    "rasterise",
    "render_map",
    "render_png",
    "trajectory_colours",
]
