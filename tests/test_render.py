"""PNG renderings of maps with trajectories."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from occupancy import FREE, UNKNOWN, MapImage, Marker, RenderError, fit_scale, render_map, render_png, trajectory_colours

RES = 0.05


@pytest.fixture()
def room() -> MapImage:
    """A 4 m × 3 m map (80 × 60 cells) with origin (-1, -0.5): free inside, unknown border."""
    pixels = np.full((60, 80), UNKNOWN, np.uint8)
    pixels[5:55, 5:75] = FREE
    return MapImage(pixels, RES, -1.0, -0.5)


def pixel_of(image: MapImage, x: float, y: float) -> tuple[int, int]:
    row, col = image.world_to_cell(x, y)
    return int(row), int(col)


def is_grey(bgr) -> bool:
    b, g, r = (int(v) for v in bgr)
    return b == g == r


def test_png_has_the_map_size_and_coloured_trajectories(tmp_path, room):
    paths = {
        "robot_0": np.array([[0.025, 0.025], [2.025, 0.025], [2.025, 2.025]]),
        "robot_1": np.array([[0.025, 1.025], [1.525, 1.025]]),
    }
    out = render_png(room, tmp_path / "maps" / "map.png", paths, legend=False, scale_bar=False)
    image = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert image.shape == (60, 80, 3)
    along_0 = image[pixel_of(room, 1.025, 0.025)]
    along_0_up = image[pixel_of(room, 2.025, 1.225)]
    along_1 = image[pixel_of(room, 0.825, 1.025)]
    assert not is_grey(along_0) and not is_grey(along_1)
    assert tuple(along_0) == tuple(along_0_up) == trajectory_colours(2)[0]
    assert tuple(along_1) == trajectory_colours(2)[1]
    # Away from the trajectories the map keeps its grey levels.
    assert tuple(image[pixel_of(room, 1.0, 0.6)]) == (FREE, FREE, FREE)
    assert tuple(image[0, 79]) == (UNKNOWN, UNKNOWN, UNKNOWN)


def test_scale_multiplies_the_size_and_keeps_positions(room):
    image = render_map(room, {"a": np.array([[0.025, 0.025], [2.025, 0.025]])}, scale=3, legend=False, scale_bar=False)
    assert image.shape == (180, 240, 3)
    row, col = pixel_of(room, 1.025, 0.025)
    assert not is_grey(image[3 * row + 1, 3 * col + 1])


def test_scale_bar_and_legend_sit_below_the_map_and_never_cover_it(room):
    plain = render_map(room, {"a": np.zeros((0, 2))}, legend=False, scale_bar=False)
    assert np.array_equal(plain, cv2.cvtColor(room.pixels, cv2.COLOR_GRAY2BGR))
    decorated = render_map(room, {"a": np.zeros((0, 2))}, scale=4)
    map_h = 4 * room.height
    assert np.array_equal(decorated[:map_h], cv2.resize(plain, None, fx=4, fy=4, interpolation=cv2.INTER_NEAREST))
    footer = decorated[map_h:]
    assert footer.shape[0] > 20 and (footer[:, :, :] == 255).all(axis=2).mean() > 0.8  # a white band
    bar_rows = np.nonzero((footer[:, 8:40] == 0).all(axis=2).all(axis=1))[0]
    assert bar_rows.size >= 3  # the black scale bar, at least 32 px long
    # the map is 4 m wide: the bar is the round length nearest a quarter of it, 1 m
    bar_len = int((footer[bar_rows[0]] == 0).all(axis=1).sum())
    assert bar_len == round(1.0 / (RES / 4))  # at 80 px per metre
    crowded = render_map(room, {f"robot_{i}": np.zeros((0, 2)) for i in range(12)}, scale_bar=False)
    assert np.array_equal(crowded[: room.height], plain)  # a long legend wraps below, the map stays whole
    for colour in trajectory_colours(12):
        assert (crowded[room.height :] == colour).all(axis=2).any(), f"legend swatch {colour} missing"


def test_title_band_above_and_start_end_markers(room):
    path = np.array([[0.025, 0.025], [2.025, 0.025], [2.025, 2.025]])
    image = render_map(room, {"a": path}, scale=5, thickness=2, title="a title", legend=False, scale_bar=False)
    band = image.shape[0] - 5 * room.height
    assert band > 10 and (image[:band] < 100).all(axis=2).any()  # dark text on the band
    colour = trajectory_colours(1)[0]
    for x, y in path[[0, -1]]:
        row, col = pixel_of(room, x, y)
        # the start disc and end square cover more than the line: the pixel 3 px off the line is coloured
        assert tuple(image[band + 5 * row + 2 - 3, 5 * col + 2]) == colour
    row, col = pixel_of(room, 1.025, 0.025)
    assert tuple(image[band + 5 * row + 2 - 3, 5 * col + 2]) == (FREE, FREE, FREE)  # mid-line: only the line


def test_markers_disc_when_filled_ring_when_not(room):
    colour = (10, 200, 30)
    markers = [Marker(1.025, 1.025, "hit", colour), Marker(2.025, 2.025, "miss", colour, filled=False)]
    image = render_map(room, markers=markers, scale=6, thickness=1, scale_bar=False)
    disc_row, disc_col = pixel_of(room, 1.025, 1.025)
    assert tuple(image[6 * disc_row + 3, 6 * disc_col + 3]) == colour
    ring_row, ring_col = pixel_of(room, 2.025, 2.025)
    centre = (6 * ring_row + 3, 6 * ring_col + 3)
    assert tuple(image[centre]) == (FREE, FREE, FREE)  # a ring leaves the cell it marks visible
    assert (image[centre[0], centre[1] : centre[1] + 8] == colour).all(axis=1).any()
    footer = image[6 * room.height :]
    assert (footer == colour).all(axis=2).sum() > 20  # both legend entries, with their symbols
    nowhere = render_map(room, markers=[Marker(float("nan"), 0.0, "lost", colour)], legend=False, scale_bar=False)
    assert not (nowhere == colour).all(axis=2).any()  # a marker without a position is not drawn


def test_fit_scale_reaches_the_long_side_with_whole_cells(room):
    assert fit_scale(room) == 10 and fit_scale(room, 80) == 1 and fit_scale(room, 81) == 2
    image = render_map(room, scale=None, legend=False, scale_bar=False)
    assert image.shape[:2] == (600, 800)
    blocks = image[:, :, 0].reshape(60, 10, 80, 10)
    assert (blocks == blocks[:, :1, :, :1]).all()  # nearest neighbour: every cell one flat 10 × 10 block


def test_many_trajectories_get_distinct_colours():
    for count in (3, 10, 14):
        assert len(set(trajectory_colours(count))) == count


def test_bad_trajectories(tmp_path, room):
    with pytest.raises(RenderError, match="N×2"):
        render_map(room, {"a": np.array([1.0, 2.0, 3.0])})
    with pytest.raises(RenderError, match="scale"):
        render_map(room, scale=0)
    with pytest.raises(RenderError, match="thickness"):
        render_png(room, tmp_path / "x.png", thickness=0)
    # Non-finite rows are dropped and far-away points are clipped, never a crash.
    wild = np.array([[np.nan, 0.0], [0.025, 0.025], [np.inf, 1.0], [1.025, 0.025], [1e12, -1e12]])
    image = render_map(room, {"a": wild}, legend=False, scale_bar=False)
    assert not is_grey(image[pixel_of(room, 0.525, 0.025)])
