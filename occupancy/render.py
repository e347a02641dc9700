"""Colour renderings of map images with trajectories, for people (not for map_server).

The map keeps its grey levels (walls black, free white, unknown grey), each
cell drawn as a ``scale``×``scale`` block (nearest neighbour, so cells stay
crisp; :func:`fit_scale` picks the scale for a given long side). An optional
title sits in a band above the map, the scale bar and the legend in a band
below it, so neither ever covers a cell.
"""

from __future__ import annotations

import colorsys
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from common.files import write_bytes
from occupancy.map_image import MapImage

BGR = tuple[int, int, int]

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
#: Long side, in pixels, of figures meant to be looked at (``fit_scale``'s default).
FIGURE_LONG_SIDE = 800
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_TEXT = 0.45  # font scale of titles, legends and the scale bar's label
_SHIFT = 4  # fixed-point fraction bits for sub-pixel vertices
_INK: BGR = (0, 0, 0)
_START_END: BGR = (64, 64, 64)  # legend colour of the start and end symbols
_ROW, _PAD = 20, 8  # legend row height and margins of the bands (px)


class RenderError(ValueError):
    """Rendering input that cannot be drawn (e.g. a trajectory that is not N×2)."""


@dataclass(frozen=True)
class Marker:
    """A point to mark: world ``x, y`` (m), a legend ``label``, a filled disc or (``filled=False``) a ring."""

    x: float
    y: float
    label: str
    colour: BGR
    filled: bool = True


def trajectory_colours(count: int) -> list[BGR]:
    """``count`` distinct BGR colours: the tab10 palette, then evenly spaced hues."""
    if count <= len(_PALETTE_BGR):
        return _PALETTE_BGR[:count]
    colours = []
    for i in range(count):
        r, g, b = colorsys.hsv_to_rgb(i / count, 0.85, 0.85)
        colours.append((int(b * 255), int(g * 255), int(r * 255)))
    return colours


def fit_scale(image: MapImage | np.ndarray, long_side: int = FIGURE_LONG_SIDE) -> int:
    """The smallest whole upscaling that gives a map (or an image) at least ``long_side`` pixels on its long side."""
    pixels = image.pixels if isinstance(image, MapImage) else image
    return max(1, math.ceil(long_side / max(*pixels.shape[:2], 1)))


def render_map(
    map_image: MapImage,
    trajectories: Mapping[str, np.ndarray] | None = None,
    *,
    scale: int | None = 1,
    thickness: int | None = None,
    scale_bar: bool = True,
    legend: bool = True,
    colours: Mapping[str, BGR] | None = None,
    markers: Sequence[Marker] = (),
    title: str | None = None,
) -> np.ndarray:
    """BGR image of the map (each cell ``scale``×``scale`` pixels) with trajectories and markers drawn.

    ``trajectories`` maps a name to an N×2 array of world x, y in metres, drawn
    as a polyline with a disc at its start and a square at its end; rows that
    are not finite are dropped. Colours come from ``colours`` by name, else
    follow the mapping's order (see :func:`trajectory_colours`). With neither
    a title, nor a scale bar, nor legend entries, the image is exactly the map.
    ``scale=None`` fits the map to :data:`FIGURE_LONG_SIDE`; ``thickness=None``
    draws lines a third of a cell wide, at least one pixel.
    """
    scale = fit_scale(map_image) if scale is None else scale
    thickness = max(1, scale // 3) if thickness is None and isinstance(scale, int) else thickness
    for name, value in (("scale", scale), ("thickness", thickness)):
        if not (isinstance(value, int) and value >= 1):
            raise RenderError(f"{name} must be a positive integer, got {value!r}")
    image = cv2.cvtColor(map_image.pixels, cv2.COLOR_GRAY2BGR)
    if scale > 1:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    paths = {name: _to_pixels(map_image, xy, scale, name) for name, xy in (trajectories or {}).items()}
    palette = dict(zip(paths, trajectory_colours(len(paths))))
    palette.update({name: tuple(c) for name, c in (colours or {}).items() if name in paths})
    size = thickness + 2
    for name, pixels in paths.items():
        if len(pixels) >= 2:
            cv2.polylines(image, [pixels], False, palette[name], thickness, cv2.LINE_8, _SHIFT)
        if len(pixels):
            _symbol(image, "start", pixels[0], palette[name], size)
            _symbol(image, "end", pixels[-1], palette[name], size)
    for marker in markers:
        centre = _to_pixels(map_image, [[marker.x, marker.y]], scale, marker.label)  # empty when not finite
        if len(centre):
            _symbol(image, "disc" if marker.filled else "ring", centre[0], marker.colour, size + 1)
    entries = _legend_entries(palette, markers) if legend else []
    footer = _footer(image.shape[1], entries, map_image.resolution / scale if scale_bar else None)
    parts = ([_title_band(image.shape[1], title)] if title else []) + [image] + ([footer] if footer is not None else [])
    return np.vstack(parts) if len(parts) > 1 else image


def render_png(
    map_image: MapImage, path: str | Path, trajectories: Mapping[str, np.ndarray] | None = None, **options
) -> Path:
    """Write :func:`render_map`'s image (same ``options``) as a PNG file at ``path`` (whatever its suffix)."""
    return write_png(path, render_map(map_image, trajectories, **options))


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Encode ``image`` (BGR or grey) as PNG and write it atomically at ``path``."""
    path = Path(path)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    return write_bytes(path, encoded.tobytes())


def _to_pixels(map_image: MapImage, points, scale: int, name: str) -> np.ndarray:
    """World N×2 x, y → fixed-point pixel vertices (x right, y down) for OpenCV."""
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
    return np.round(px).astype(np.int32)


def _symbol(image: np.ndarray, kind: str, centre, colour: BGR, size: int, shift: int = _SHIFT) -> None:
    """Draw a legend symbol of ``kind`` (line, start, end, disc, ring) centred on fixed-point ``centre``."""
    x, y = int(centre[0]), int(centre[1])
    r = size << shift
    if kind == "line":
        cv2.line(image, (x - 2 * r, y), (x + 2 * r, y), colour, 2, cv2.LINE_8, shift)
    elif kind in ("start", "disc"):
        cv2.circle(image, (x, y), r, colour, -1, cv2.LINE_8, shift)
        if kind == "disc":
            cv2.circle(image, (x, y), r, _INK, 1, cv2.LINE_8, shift)
    elif kind == "end":
        cv2.rectangle(image, (x - r, y - r), (x + r, y + r), colour, -1, cv2.LINE_8, shift)
    elif kind == "ring":
        cv2.circle(image, (x, y), r, colour, 2, cv2.LINE_8, shift)


def _legend_entries(palette: Mapping[str, BGR], markers: Sequence[Marker]) -> list[tuple[str, str, BGR]]:
    """(label, symbol kind, colour) per trajectory, the start and end symbols, and each distinct marker."""
    entries = [(name, "line", colour) for name, colour in palette.items()]
    if palette:
        entries += [("start", "start", _START_END), ("end", "end", _START_END)]
    for marker in markers:
        entry = (marker.label, "disc" if marker.filled else "ring", tuple(marker.colour))
        if entry not in entries:
            entries.append(entry)
    return entries


def _title_band(width: int, title: str) -> np.ndarray:
    band = np.full((_ROW + 2 * _PAD, width, 3), 255, np.uint8)
    cv2.putText(band, title, (_PAD, _ROW + _PAD // 2), _FONT, _TEXT + 0.1, _INK, 1, cv2.LINE_AA)
    return band


def _footer(width: int, entries: list[tuple[str, str, BGR]], metres_per_pixel: float | None) -> np.ndarray | None:
    """A white band: the scale bar on its first row, then the legend entries, wrapped to ``width``."""
    bar = _scale_bar_length(width, metres_per_pixel) if metres_per_pixel else None
    if bar is None and not entries:
        return None
    places, x, row = [], _PAD, 1 if bar else 0
    for label, kind, colour in entries:
        w = 36 + cv2.getTextSize(label, _FONT, _TEXT, 1)[0][0]
        if x > _PAD and x + w > width:
            x, row = _PAD, row + 1
        places.append((x, row, label, kind, colour))
        x += w + 2 * _PAD
    rows = row + 1 if entries else row
    band = np.full((rows * _ROW + 2 * _PAD, width, 3), 255, np.uint8)
    if bar:
        length, pixels = bar
        y = _PAD + _ROW // 2
        cv2.rectangle(band, (_PAD, y - 2), (_PAD + pixels - 1, y + 2), _INK, -1)  # corners inclusive
        cv2.putText(band, f"{length:g} m", (2 * _PAD + pixels, y + 5), _FONT, _TEXT, _INK, 1, cv2.LINE_AA)
    for x, row, label, kind, colour in places:
        y = _PAD + row * _ROW + _ROW // 2
        _symbol(band, kind, (x + 12, y), colour, 4, shift=0)
        cv2.putText(band, label, (x + 30, y + 5), _FONT, _TEXT, _INK, 1, cv2.LINE_AA)
    return band


def _scale_bar_length(width: int, metres_per_pixel: float) -> tuple[float, int] | None:
    """A round length (1, 2 or 5 × 10^k m) near a quarter of ``width``, and its length in pixels."""
    target = width / 4 * metres_per_pixel
    if not target > 0:
        return None
    magnitude = 10.0 ** math.floor(math.log10(target))
    length = max(m * magnitude for m in (1, 2, 5) if m * magnitude <= target)
    pixels = round(length / metres_per_pixel)
    return (length, pixels) if pixels >= 10 else None
