"""Canvases: map images resampled onto a common pixel grid of the world frame.

Every map carries its origin and resolution, so two maps are placed relative to
each other by metadata alone. Used by the protocol's merge and distance and by the
map metrics.
"""

from __future__ import annotations

import numpy as np

from occupancy.map_image import UNKNOWN, MapImage


def union_canvas(a: MapImage, b: MapImage) -> MapImage:
    """An all-unknown image covering both maps, at the finer resolution."""
    ax0, ay0, ax1, ay1 = a.extent
    bx0, by0, bx1, by1 = b.extent
    return MapImage.blank(
        min(ax0, bx0), min(ay0, by0), max(ax1, bx1), max(ay1, by1), min(a.resolution, b.resolution), UNKNOWN
    )


def resample_onto(source: MapImage, canvas: MapImage) -> np.ndarray:
    """``source`` on the grid of ``canvas`` by nearest neighbour; uncovered cells unknown.

    Each canvas cell takes the source cell that contains its centre. The grids
    are axis-aligned, so the lookup is separable into one column and one row
    index vector. When the grids coincide (same resolution, origins a whole
    number of cells apart) this is an exact copy; when they are identical the
    source pixels are returned as they are (read-only use).
    """
    if _same_grid(source, canvas):
        return source.pixels
    out = np.full((canvas.height, canvas.width), UNKNOWN, np.uint8)
    x_centres, _ = canvas.cell_to_world(0, np.arange(canvas.width))
    _, y_centres = canvas.cell_to_world(np.arange(canvas.height), 0)
    rows, _ = source.world_to_cell(source.origin_x, y_centres)
    _, cols = source.world_to_cell(x_centres, source.origin_y)
    row_ok = (rows >= 0) & (rows < source.height)
    col_ok = (cols >= 0) & (cols < source.width)
    if row_ok.any() and col_ok.any():
        into = (_run(np.flatnonzero(row_ok)), _run(np.flatnonzero(col_ok)))
        taken = (_run(rows[row_ok]), _run(cols[col_ok]))
        if all(isinstance(i, slice) for i in into + taken):  # grids a whole number of cells apart: a block copy
            out[into] = source.pixels[taken]
        else:
            out[np.ix_(row_ok, col_ok)] = source.pixels[np.ix_(rows[row_ok], cols[col_ok])]
    return out


def _run(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice when its values are consecutive and ascending, else unchanged."""
    if len(index) > 1 and not (np.diff(index) == 1).all():
        return index
    return slice(int(index[0]), int(index[-1]) + 1)


def _same_grid(m: MapImage, canvas: MapImage) -> bool:
    return (
        m.pixels.shape == canvas.pixels.shape
        and m.resolution == canvas.resolution
        and m.origin_x == canvas.origin_x
        and m.origin_y == canvas.origin_y
    )
