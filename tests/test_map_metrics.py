import math

import numpy as np
import pytest

from common.geometry import rectangle
from occupancy import FREE, UNKNOWN, MapImage
from occupancy.metrics import (
    free_cells,
    occupied_cells,
    orange_correspondence,
    score_map,
)
from sim.arena import Arena

TRUTH = Arena([rectangle((0.0, 0.0), (4.0, 4.0))]).truth_map(0.05)


def test_the_truth_scores_perfectly_against_itself():
    score = score_map(TRUTH, TRUTH)
    assert (score.coverage, score.free_precision, score.wall_recall) == (1.0, 1.0, 1.0)
    assert score.true_free_cells == score.map_free_cells > 0
    assert set(score.as_dict()) >= {"coverage", "free_precision", "wall_recall"}


def test_half_a_map_covers_half_with_full_precision():
    half = TRUTH.pixels.copy()
    x, _ = TRUTH.cell_to_world(0, np.arange(TRUTH.width))
    half[:, x > 0.0] = UNKNOWN
    score = score_map(MapImage(half, TRUTH.resolution, TRUTH.origin_x, TRUTH.origin_y), TRUTH)
    assert score.coverage == pytest.approx(0.5, abs=0.02)
    assert score.free_precision == 1.0
    assert score.wall_recall == pytest.approx(0.5, abs=0.05)


def test_free_cells_beyond_the_walls_lower_the_precision():
    bloated = MapImage.blank(-3.0, -3.0, 3.0, 3.0, 0.05, FREE)  # 6 x 6 m all free, no walls
    score = score_map(bloated, TRUTH)
    assert score.coverage == 1.0
    assert score.free_precision == pytest.approx(np.count_nonzero(TRUTH.pixels == FREE) / bloated.pixels.size, rel=0.02)
    assert score.wall_recall == 0.0


def test_walls_one_cell_off_still_count_and_grids_may_differ():
    coarse = Arena([rectangle((0.02, 0.0), (4.0, 4.0))]).truth_map(0.1, margin=0.4)  # shifted, other grid
    score = score_map(coarse, TRUTH)
    assert score.wall_recall > 0.95
    assert score.coverage > 0.97 and score.free_precision > 0.97


def test_grey_levels_follow_the_map_server_thresholds():
    levels = np.array([0, 89, 90, 205, 206, 254, 255], np.uint8)
    assert free_cells(levels).tolist() == [False, False, False, False, True, True, True]
    assert occupied_cells(levels).tolist() == [True, True, False, False, False, False, False]


def test_empty_map_gives_nan_precision():
    empty = MapImage.blank(-1.0, -1.0, 1.0, 1.0, 0.05, UNKNOWN)
    score = score_map(empty, TRUTH)
    assert score.coverage == 0.0 and math.isnan(score.free_precision)


def strip(x0: float, x1: float, level: int = FREE) -> MapImage:
    """A 10 x 4 cell map (1 m cells, x from 0 to 10), ``level`` where x0 <= x < x1, unknown elsewhere."""
    px = np.full((4, 10), UNKNOWN, np.uint8)
    px[:, x0:x1] = level
    return MapImage(px, 1.0, 0.0, 0.0)


def test_orange_correspondence_counts_orange_pixels_in_the_agreed_area():
    locals_ = [strip(0, 8), strip(0, 8), strip(0, 6), strip(2, 10), strip(4, 10)]
    # free in all five: x 4-6; in >= 4: x 2-8; in >= 3: x 0-8 (x 8-10 only in two)
    globals_ = [strip(4, 6, 250), strip(0, 10, 245), strip(0, 10, 230)]
    rows = orange_correspondence(locals_, globals_)
    assert rows[0] == {5: 1.0, 4: 1.0, 3: 1.0}
    assert rows[1] == {5: pytest.approx(0.2), 4: pytest.approx(0.6), 3: pytest.approx(0.8)}
    assert all(math.isnan(v) for v in rows[2].values())  # 230 is not orange
    with pytest.raises(ValueError):
        orange_correspondence([], globals_)
