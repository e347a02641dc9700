"""Colour renderings of map images with trajectories, for people (not for map_server)."""

from __future__ import annotations

import colorsys
import math
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from common.files import write_bytes
from occupancy.map_image import MapImage

#: Matplotlib's "tab10" palette as BGR, the first colours handed to trajectories.
_PALETTE_BGR = [
    (180, 119, 31),
    (14, 127, 255),
    (44, 160, 44),
    (40, 39, 214),
    (189, 103, 148),
    (75, 86, 140),
    (194, 119, 227),
    (34, 189, 188),
    (207, 190, 23),
    (127, 127, 127),
]
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_SHIFT = 4  # fixed-point fraction bits for sub-pixel polyline vertices


class RenderError(ValueError):
    """Rendering input that cannot be drawn (e.g. a trajectory that is not N×2)."""


def trajectory_colours(count: int) -> list[tuple[int, int, int]]:
    """``count`` distinct BGR colours: the tab10 palette, then evenly spaced hues."""
    if count <= len(_PALETTE_BGR):
        return _PALETTE_BGR[:count]
    colours = []
    for i in range(count):
        r, g, b = colorsys.hsv_to_rgb(i / count, 0.85, 0.85)
        colours.append((int(b * 255), int(g * 255), int(r * 255)))
    return colours


def render_map(
    map_image: MapImage,
    trajectories: Mapping[str, np.ndarray] | None = None,
    *,
    scale: int = 1,
    thickness: int = 1,
    scale_bar: bool = True,
    legend: bool = True,
) -> np.ndarray:
    """BGR image of the map (each cell ``scale``×``scale`` pixels) with trajectories drawn.

    ``trajectories`` maps a name to an N×2 array of world x, y in metres, drawn
    as a polyline with a dot at its start; rows that are not finite are dropped.
    Colours follow the mapping's order (see :func:`trajectory_colours`).
    """
    for name, value in (("scale", scale), ("thickness", thickness)):
        if not (isinstance(value, int) and value >= 1):
            raise RenderError(f"{name} must be a positive integer, got {value!r}")
    image = cv2.cvtColor(map_image.pixels, cv2.COLOR_GRAY2BGR)
    if scale > 1:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    paths = _trajectory_pixels(map_image, trajectories or {}, scale)
    for pixels, colour in zip(paths.values(), trajectory_colours(len(paths))):
        if len(pixels) >= 2:
            cv2.polylines(image, [pixels], False, colour, thickness, cv2.LINE_8, _SHIFT)
        if len(pixels):
            cv2.circle(image, tuple(pixels[0]), (thickness + 2) << _SHIFT, colour, -1, cv2.LINE_8, _SHIFT)
    if legend and paths:
        _draw_legend(image, list(paths), trajectory_colours(len(paths)))
    if scale_bar:
        _draw_scale_bar(image, map_image.resolution / scale)
    return image


def render_png(
    map_image: MapImage,
    path: str | Path,
    trajectories: Mapping[str, np.ndarray] | None = None,
    *,
    scale: int = 1,
    thickness: int = 1,
    scale_bar: bool = True,
    legend: bool = True,
) -> Path:
    """Write :func:`render_map`'s image as a PNG file at ``path`` (whatever its suffix)."""
    path = Path(path)
    image = render_map(map_image, trajectories, scale=scale, thickness=thickness, scale_bar=scale_bar, legend=legend)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    return write_bytes(path, encoded.tobytes())


def _trajectory_pixels(
    map_image: MapImage, trajectories: Mapping[str, np.ndarray], scale: int
) -> dict[str, np.ndarray]:
    """World N×2 arrays → fixed-point pixel vertices (x right, y down) for OpenCV."""
    out = {}
    for name, points in trajectories.items():
        xy = np.asarray(points, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise RenderError(f"trajectory {name!r} must be an N×2 array of x, y, got shape {xy.shape}")
        xy = xy[np.isfinite(xy).all(axis=1)]
        col = (xy[:, 0] - map_image.origin_x) / map_image.resolution
        row = map_image.height - (xy[:, 1] - map_image.origin_y) / map_image.resolution
        # Cell edges are at integers here, OpenCV puts pixel centres there: shift by half a pixel.
        px = np.column_stack((col, row)) * scale - 0.5
        # Keep vertices within OpenCV's coordinate range; drawing clips them to the image.
        limit = 1 << (30 - _SHIFT)
        px = np.clip(px * (1 << _SHIFT), -limit, limit)
        out[str(name)] = np.round(px).astype(np.int32)
    return out


def _draw_legend(image: np.ndarray, names: list[str], colours: list[tuple[int, int, int]]) -> None:
    """Names with colour swatches, top left; left out when it would cover much of a small image."""
    line_h = 14
    width = 28 + max(cv2.getTextSize(n, _FONT, 0.4, 1)[0][0] for n in names)
    height = 6 + line_h * len(names)
    if width > image.shape[1] // 2 or height > image.shape[0] // 3:
        return
    cv2.rectangle(image, (2, 2), (4 + width, height), (255, 255, 255), -1)
    for i, (name, colour) in enumerate(zip(names, colours)):
        y = 4 + line_h * i + line_h // 2
        cv2.line(image, (6, y), (22, y), colour, 2)
        cv2.putText(image, name, (26, y + 4), _FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)


def _draw_scale_bar(image: np.ndarray, metres_per_pixel: float) -> None:
    """A black bar of a round length (1, 2 or 5 × 10^k m) near a quarter of the width."""
    height, width = image.shape[:2]
    target = width / 4 * metres_per_pixel
    if target <= 0 or height < 24:
        return
    magnitude = 10.0 ** math.floor(math.log10(target))
    length = max(m * magnitude for m in (1, 2, 5) if m * magnitude <= target)
    bar = round(length / metres_per_pixel)
    if bar < 10:
        return
    x0, y0 = 8, height - 8
    cv2.rectangle(image, (x0, y0 - 3), (x0 + bar, y0), (0, 0, 0), -1)
    label = f"{length:g} m"
    cv2.putText(image, label, (x0, y0 - 7), _FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
