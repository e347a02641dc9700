import cv2
import numpy as np

from occupancy.map_image import FREE, OCCUPIED, UNKNOWN, MapImage
from occupancy.render import FIGURE_LONG_SIDE
from sim.consensus import equal_merge, free_agreement
from sim.figures import (
    PALETTE,
    agreement_colours,
    consensus_figure,
    global_colours,
    global_figure,
)

#: Figure layout (``with_legend``): the map, enlarged by the smallest whole factor that makes its long side
#: at least FIGURE_LONG_SIDE pixels, sits below a TITLE_H-pixel title band, flush with the left edge; the
#: legend is to its right.
TITLE_H = 30


def _scale(rows, cols):
    return -(-FIGURE_LONG_SIDE // max(rows, cols))
LEGEND_ORDER = ["orange", "coral", "light purple", "eggplant", "dark blue", "black"]


def test_agreement_colours_follow_the_thesis_palette():
    counts = np.array([[5, 4, 3, 2, 1, 0]], np.uint8)
    image, legend = agreement_colours(counts, 5)
    expected = ["orange", "coral", "light purple", "eggplant", "dark blue", "black"]
    assert [tuple(image[0, i]) for i in range(6)] == [PALETTE[c] for c in expected]
    assert [c for c, _ in legend] == expected


def test_global_map_grey_bands():
    pixels = np.array([[254, 240, 235, 225, 215, 207, 205, 0]], np.uint8)
    image, _ = global_colours(MapImage(pixels, 0.05, 0.0, 0.0))
    names = ["orange", "orange", "coral", "light purple", "eggplant", "dark blue", "black", "black"]
    assert [tuple(image[0, i]) for i in range(8)] == [PALETTE[c] for c in names]


def test_equal_merge_and_agreement_on_the_union_canvas():
    a = MapImage(np.full((4, 4), FREE, np.uint8), 0.05, 0.0, 0.0)
    b = MapImage(np.full((4, 4), FREE, np.uint8), 0.05, 0.1, 0.0)  # two cells to the right
    merged = equal_merge([a, b])
    assert merged.pixels.shape == (4, 6)
    assert merged.pixels[0, 0] == round((FREE + UNKNOWN) / 2) and merged.pixels[0, 3] == FREE
    _, counts = free_agreement([a, b], median=False)
    assert counts[0].tolist() == [1, 1, 2, 2, 1, 1]


# --- the PNG figures ------------------------------------------------------------
def _read(path):
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, f"{path} is not a readable image"
    return image


def _cell_pixel(figure, row, col, scale):
    """BGR of the figure at the centre of map cell (row, col), cells ``scale`` pixels wide."""
    return tuple(int(v) for v in figure[TITLE_H + scale * row + scale // 2, scale * col + scale // 2])


def _fill(m, x0, x1, y0, y1, value):
    """Set the cells of ``m`` covering world box [x0, x1] x [y0, y1] (row 0 is the max-y edge)."""
    res = m.resolution
    cols = slice(round((x0 - m.origin_x) / res), round((x1 - m.origin_x) / res))
    rows = slice(m.height - round((y1 - m.origin_y) / res), m.height - round((y0 - m.origin_y) / res))
    m.pixels[rows, cols] = value


def _swatches(figure, left):
    """Centre (row, col) of each legend colour's solid swatch (at least 11 x 11 px) right of column ``left``."""
    found = {}
    for name in LEGEND_ORDER:
        solid = np.all(figure[:, left:] == PALETTE[name], axis=2).astype(np.uint8)
        core = cv2.erode(solid, np.ones((11, 11), np.uint8))  # text and anti-aliasing leave no 11 x 11 block
        rows, cols = np.nonzero(core)
        assert rows.size, f"no {name} swatch in the legend"
        found[name] = (rows.mean(), cols.mean() + left)
    return found


def _assert_legend(figure, map_width_px):
    swatches = _swatches(figure, map_width_px)
    rows = [swatches[name][0] for name in LEGEND_ORDER]
    assert rows == sorted(rows) and len(set(rows)) == len(rows)  # one per line, in the legend's order
    assert all(col > map_width_px for _, col in swatches.values())  # to the right of the map


def _five_robot_maps():
    """Five all-free local maps, 3 m x 1 m in total, robot k covering x >= 0.6 k: so the column
    band [0.6 j, 0.6 (j + 1)] is free in j + 1 maps. Robot 0 never saw the top of band 0, and every
    robot has a wall along the top of band 4. Robot 2 has a one-cell hole in band 3."""
    maps = [MapImage(np.full((10, 30 - 6 * k), FREE, np.uint8), 0.1, 0.6 * k, 0.0) for k in range(5)]
    _fill(maps[0], 0.0, 0.6, 0.7, 1.0, UNKNOWN)
    for m in maps:
        _fill(m, 2.4, 3.0, 0.7, 1.0, OCCUPIED)
    _fill(maps[2], 2.1, 2.2, 0.4, 0.5, UNKNOWN)  # a one-cell gap in band 3, canvas cell (5, 21)
    return maps


def test_consensus_figure_shows_the_agreement_in_the_thesis_colours(tmp_path):
    figure = _read(consensus_figure(_five_robot_maps(), tmp_path / "consensus.png", title="five robots"))
    rows, cols = 10, 30  # the union canvas, in cells
    scale = _scale(rows, cols)
    assert scale * cols >= FIGURE_LONG_SIDE and scale * (cols - 1) < FIGURE_LONG_SIDE
    assert figure.shape[0] >= TITLE_H + scale * rows
    assert figure.shape[1] > scale * cols + 100  # room for the legend labels
    by_agreement = ["dark blue", "eggplant", "light purple", "coral", "orange"]  # free in 1, 2, 3, 4, 5
    for band, name in enumerate(by_agreement):
        centre = 6 * band + 3
        assert _cell_pixel(figure, 6, centre, scale) == PALETTE[name], f"band {band}, low half"
        assert _cell_pixel(figure, 8, centre - 2, scale) == PALETTE[name], f"band {band}, low half"
    assert _cell_pixel(figure, 5, 21, scale) == PALETTE["coral"]  # the thesis' size-3 median fills the hole
    # top (max-y) rows: band 0 unexplored by its only robot, band 4 a wall for all: both free in none
    assert _cell_pixel(figure, 1, 3, scale) == PALETTE["black"]
    assert _cell_pixel(figure, 1, 27, scale) == PALETTE["black"]
    assert [_cell_pixel(figure, 1, 6 * band + 3, scale) for band in (1, 2, 3)] == [PALETTE[n] for n in by_agreement[1:4]]
    # the map area uses the palette only, and every one of its colours
    map_area = figure[TITLE_H : TITLE_H + scale * rows, : scale * cols].reshape(-1, 3)
    assert {tuple(int(v) for v in c) for c in np.unique(map_area, axis=0)} == {PALETTE[n] for n in LEGEND_ORDER}
    assert (figure[:TITLE_H] < 100).all(axis=2).any()  # a title in black text above the map
    _assert_legend(figure, scale * cols)


GREY_BANDS = [  # grey level, its colour (thesis: 240-255 orange; 205 and below black)
    (254, "orange"), (240, "orange"), (239, "coral"), (231, "coral"), (230, "light purple"), (223, "light purple"),
    (222, "eggplant"), (214, "eggplant"), (213, "dark blue"), (206, "dark blue"), (205, "black"), (89, "black"),
    (0, "black"),
]


def test_global_figure_colours_every_cell_by_its_grey_band(tmp_path):
    height, band_w = 60, 3
    pixels = np.repeat(np.array([[g for g, _ in GREY_BANDS]], np.uint8), band_w, axis=1).repeat(height, axis=0)
    pixels[:10, :band_w] = OCCUPIED  # a wall at the top (max-y) end of the 254 band
    global_map = MapImage(pixels, 0.05, -1.0, 2.0)
    figure = _read(global_figure(global_map, tmp_path / "nested" / "global.png"))
    width = pixels.shape[1]
    scale = _scale(height, width)
    # the map is taller than the legend: the figure is the title band plus the enlarged map
    assert figure.shape[0] == TITLE_H + scale * height
    assert figure.shape[1] > scale * width + 100
    colour_of = dict(GREY_BANDS)
    expected = np.array([[PALETTE[colour_of[v]] for v in row] for row in pixels], np.uint8)
    expected = expected.repeat(scale, axis=0).repeat(scale, axis=1)
    np.testing.assert_array_equal(figure[TITLE_H : TITLE_H + scale * height, : scale * width], expected)
    assert _cell_pixel(figure, 0, 0, scale) == PALETTE["black"] and _cell_pixel(figure, height - 1, 0, scale) == PALETTE["orange"]
    _assert_legend(figure, scale * width)
