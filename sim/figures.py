"""Colour-legended PNGs in the thesis' palette (ch. 4.2, Figures 4.6-4.17).

The merge of the local maps is coloured by how many local maps agree that a cell
is free: all of them orange, one fewer coral, two fewer light purple, down to
two eggplant, a single one dark blue, none (unexplored or occupied) black.
A robot's global map, a grey image, gets "a similar colour gradient applied to
each grey-level range" (ch. 4.2): orange is the thesis' 240-255; the other
bands, which the thesis does not give, split the rest of the free range
206-239 evenly (our choice); 205 and below (unknown, occupied) is black.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from occupancy.map_image import MapImage
from occupancy.metrics import ORANGE_MIN
from occupancy.render import fit_scale, write_png
from sim.consensus import free_agreement

#: The thesis' six colours, BGR.
PALETTE = {
    "orange": (0, 165, 255),
    "coral": (80, 127, 255),
    "light purple": (230, 160, 197),
    "eggplant": (81, 64, 97),
    "dark blue": (139, 0, 0),
    "black": (0, 0, 0),
}
#: Grey-level bands of a global map: (lowest grey level, colour), highest first.
GLOBAL_BANDS = ((ORANGE_MIN, "orange"), (231, "coral"), (223, "light purple"), (214, "eggplant"), (206, "dark blue"))
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def agreement_colours(counts: np.ndarray, n_maps: int) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """BGR image of per-cell free-agreement ``counts`` out of ``n_maps``, and its legend entries."""
    image = np.zeros((*counts.shape, 3), np.uint8)
    legend = []
    levels = [
        ("orange", counts >= n_maps, f"free in all {n_maps}"),
        ("coral", counts == n_maps - 1, f"free in {n_maps - 1}"),
        ("light purple", counts == n_maps - 2, f"free in {n_maps - 2}"),
        ("eggplant", (counts >= 2) & (counts <= n_maps - 3), "free in 2" if n_maps == 5 else f"free in 2-{n_maps - 3}"),
        ("dark blue", counts == 1, "free in 1"),
    ]
    taken = np.zeros(counts.shape, bool)
    for colour, mask, label in levels:
        mask = mask & ~taken & (counts >= 1)  # with few maps the levels overlap: the first one wins
        image[mask] = PALETTE[colour]
        taken |= mask
        legend.append((colour, label))
    legend.append(("black", "free in none (unexplored or occupied)"))
    return image, legend


def global_colours(global_map: MapImage) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """BGR image of a (grey, merged) global map by grey-level bands, and its legend entries."""
    pixels = global_map.pixels
    image = np.zeros((*pixels.shape, 3), np.uint8)
    legend = []
    upper = 256
    for lowest, colour in GLOBAL_BANDS:
        mask = (pixels >= lowest) & (pixels < upper)
        image[mask] = PALETTE[colour]
        legend.append((colour, f"grey {lowest}-{upper - 1}"))
        upper = lowest
    legend.append(("black", f"grey 0-{upper - 1} (unknown, occupied)"))
    return image, legend


def with_legend(image: np.ndarray, legend: Sequence[tuple[str, str]], title: str, scale: int | None = None) -> np.ndarray:
    """``image`` enlarged ``scale`` times (default: to ``FIGURE_LONG_SIDE``), a title above and the colour legend
    to the right."""
    scale = fit_scale(image) if scale is None else scale
    big = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    row_h, pad, swatch = 22, 10, 14
    text_w = max(cv2.getTextSize(label, _FONT, 0.45, 1)[0][0] for _, label in legend) + swatch + 3 * pad
    height = max(big.shape[0], len(legend) * row_h + pad) + 30
    canvas = np.full((height, big.shape[1] + text_w, 3), 255, np.uint8)
    cv2.putText(canvas, title, (pad, 20), _FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    canvas[30 : 30 + big.shape[0], : big.shape[1]] = big
    x = big.shape[1] + pad
    for i, (colour, label) in enumerate(legend):
        y = 30 + pad + i * row_h
        cv2.rectangle(canvas, (x, y), (x + swatch, y + swatch), PALETTE[colour], -1)
        cv2.rectangle(canvas, (x, y), (x + swatch, y + swatch), (128, 128, 128), 1)
        cv2.putText(canvas, label, (x + swatch + pad, y + swatch - 2), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return canvas


def consensus_figure(local_maps: Sequence[MapImage], path: str | Path, title: str = "merge of the local maps") -> Path:
    """The thesis' coloured merge of the local maps (Figure 4.6(f)) as a PNG."""
    _, counts = free_agreement(local_maps)
    image, legend = agreement_colours(counts, len(local_maps))
    return write_png(path, with_legend(image, legend, title))


def global_figure(global_map: MapImage, path: str | Path, title: str = "global map") -> Path:
    """A robot's global map coloured by grey-level bands (Figure 4.6(b)) as a PNG."""
    image, legend = global_colours(global_map)
    return write_png(path, with_legend(image, legend, title))
