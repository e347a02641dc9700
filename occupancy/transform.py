"""A map image expressed in another frame: rotation and translation, nearest-neighbour resampling.

Robots that do not share a world frame (issue 11) put a peer's map into their
own frame before comparing or merging it. The result stays axis-aligned at the
input's resolution; its origin is a whole number of cells, so it lies on the
grid of every map whose origin is (the log-odds grid's maps are, see
``occupancy.grid``) and ``occupancy.canvas`` then places them by an exact copy.
"""

from __future__ import annotations

import cv2
import numpy as np

from common.types import Pose2
from occupancy.map_image import UNKNOWN, MapImage

#: Slack when snapping a coordinate to whole cells, so that -2.75 / 0.05 is -55, not -56.
_SNAP_EPS = 1e-6
_ORIGIN_DIGITS = 9


def transform_map(image: MapImage, pose: Pose2) -> MapImage:
    """``image`` in the frame ``pose`` maps it into: a point ``p`` of the image's frame is at
    ``pose.transform_points(p)`` in the result's frame.

    The output covers the rotated image's bounding box (so its sides are at most
    the input's diagonal); cells outside the rotated input are unknown (205).
    """
    res = image.resolution
    x0, y0, x1, y1 = image.extent
    corners = pose.transform_points(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    lo = np.floor(corners.min(axis=0) / res + _SNAP_EPS)
    hi = np.ceil(corners.max(axis=0) / res - _SNAP_EPS)
    width, height = int(max(1, hi[0] - lo[0])), int(max(1, hi[1] - lo[1]))
    origin_x, origin_y = (float(round(v * res, _ORIGIN_DIGITS)) for v in lo)  # -2.4, not -2.4000000000000004
    out = MapImage(np.empty((height, width), np.uint8), res, origin_x, origin_y)
    matrix = pixel_affine(image, out, pose)
    pixels = cv2.warpAffine(
        image.pixels,
        matrix,
        (width, height),
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=UNKNOWN,
    )
    return MapImage(pixels, res, out.origin_x, out.origin_y)


def pixel_affine(source: MapImage, target: MapImage, pose: Pose2) -> np.ndarray:
    """The 2×3 map from ``target`` pixel (col, row) to ``source`` pixel (col, row), cv2's
    ``WARP_INVERSE_MAP`` form, where ``pose`` maps the source's frame into the target's.

    Pixel centres sit at integer coordinates (cv2's convention).
    """
    to_world_t = _pixel_to_world(target)
    inv = pose.inverse().matrix()
    to_pixel_s = np.linalg.inv(_pixel_to_world(source))
    return (to_pixel_s @ inv @ to_world_t)[:2]


def _pixel_to_world(m: MapImage) -> np.ndarray:
    """Homogeneous 3×3 map from pixel (col, row) centre coordinates to world (x, y)."""
    r = m.resolution
    return np.array(
        [
            [r, 0.0, m.origin_x + 0.5 * r],
            [0.0, -r, m.origin_y + (m.height - 0.5) * r],
            [0.0, 0.0, 1.0],
        ]
    )

