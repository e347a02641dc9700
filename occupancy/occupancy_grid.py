"""A map image as the cells of a ROS ``nav_msgs/OccupancyGrid``, the values map_server publishes.

An image pixel ``v`` (negate 0) is the occupancy probability ``p = (255 - v) / 255``;
cells are 0 (free), 100 (occupied) or −1 (unknown), in rows from the bottom
(``origin``) up, while the image's row 0 is its top edge.

- ``trinary`` (our local maps, and the mode our YAML files name): ``p >= occupied_thresh``
  → 100, ``p <= free_thresh`` → 0, anything else → −1: exactly what map_server
  publishes for our PGM + YAML.
- ``scale`` (the grey global maps, which blend walls into greys): as map_server's
  scale mode, ``p`` between the thresholds maps linearly onto 1..99, so a wall
  one map saw stays visible in RViz; the unknown level 205 is −1 (map_server's
  scale mode marks unknown by transparency, which a PGM has not).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from occupancy.map_image import FREE_THRESH, OCCUPIED_THRESH, UNKNOWN, MapImage

UNKNOWN_CELL = -1


def occupancy_cells(image: MapImage, mode: Literal["trinary", "scale"] = "trinary") -> np.ndarray:
    """The image's cells as int8 values 0..100 and −1, shape (height, width), row 0 at ``origin``."""
    p = (255.0 - image.pixels[::-1].astype(np.float64)) / 255.0
    if mode == "trinary":
        cells = np.full(p.shape, UNKNOWN_CELL, np.int8)
    elif mode == "scale":
        ramp = (p - FREE_THRESH) / (OCCUPIED_THRESH - FREE_THRESH) * 100.0
        cells = np.clip(np.rint(ramp), 1, 99).astype(np.int8)
        cells[image.pixels[::-1] == UNKNOWN] = UNKNOWN_CELL
    else:
        raise ValueError(f"unknown occupancy mode {mode!r}: trinary or scale")
    cells[p >= OCCUPIED_THRESH] = 100
    cells[p <= FREE_THRESH] = 0
    return cells
