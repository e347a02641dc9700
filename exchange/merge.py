"""The thesis' map merge (equal-weight blend + radius-1 median) and the RMSD gate distance.

``keep_occupied`` is the option docs/architecture.md lists beyond the thesis: the blend of a
wall (0) with a cell the other map never observed (205) is 102, above map_server's
occupied threshold, so the thesis' merge erases every wall only one robot has
seen. With the option such cells keep the wall's value; disagreements between
two observations (wall against free) are still averaged.
"""

from __future__ import annotations

import cv2
import numpy as np

from exchange.align import align
from occupancy import UNKNOWN, MapImage
from occupancy.metrics import occupied_cells


def merge(a: MapImage, b: MapImage, keep_occupied: bool = False) -> MapImage:
    """Blend two maps with equal weights on their union canvas, then median-filter.

    The result is grey, no longer trinary: repeated merges make a cell's level
    record how often and how recently the swarm agreed on it. Symmetric in
    ``a`` and ``b``. ``keep_occupied``: a wall seen by one map where the other has
    no observation stays a wall (see the module docstring).
    """
    pair = align(a, b)
    blended = cv2.addWeighted(pair.a[..., np.newaxis], 0.5, pair.b[..., np.newaxis], 0.5, 0)
    if keep_occupied:
        blended = blended.reshape(pair.a.shape)  # H×W whether or not cv2 kept the channel axis
        wall_a = occupied_cells(pair.a) & (pair.b == UNKNOWN)
        wall_b = occupied_cells(pair.b) & (pair.a == UNKNOWN)
        blended[wall_a] = pair.a[wall_a]
        blended[wall_b] = pair.b[wall_b]
    return pair.image(median_disk1(blended.reshape(pair.a.shape)))


def median_disk1(image: np.ndarray) -> np.ndarray:
    """``skimage.filters.median(image, disk(1))`` (thesis section 2.3, step 4), the same cells, 10x faster.

    ``disk(1)`` is the cell and its four neighbours, edges repeated (the filter's
    ``nearest`` mode). The median of five is the median of three: the centre,
    the larger of the two pair minima and the smaller of the two pair maxima
    (north/south and west/east), a few vectorised minima and maxima instead of
    a rank filter.
    """
    p = np.pad(image, 1, mode="edge")
    north, south, west, east = p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]
    low = np.maximum(np.minimum(north, south), np.minimum(west, east))
    high = np.minimum(np.maximum(north, south), np.maximum(west, east))
    centre = p[1:-1, 1:-1]
    return np.maximum(np.minimum(centre, low), np.minimum(np.maximum(centre, low), high))


def rmsd(a: MapImage, b: MapImage) -> float:
    """Root-mean-square grey-level difference on the union canvas (float64)."""
    pair = align(a, b)
    diff = pair.a.astype(np.float64)
    diff -= pair.b
    diff *= diff  # in place: one float64 canvas, no temporaries
    return float(np.sqrt(diff.mean()))
