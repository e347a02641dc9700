"""Union-canvas alignment of two map images by their metadata."""

import numpy as np
import pytest

from exchange.align import align, resample_onto, union_canvas
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage


def _map(height, width, resolution, origin_x, origin_y, value=FREE):
    return MapImage(np.full((height, width), value, np.uint8), resolution, origin_x, origin_y)


def test_same_grid_is_untouched():
    rng = np.random.default_rng(1)
    a = MapImage(rng.integers(0, 256, (30, 40), dtype=np.uint8), 0.05, -1.0, 2.0)
    b = MapImage(rng.integers(0, 256, (30, 40), dtype=np.uint8), 0.05, -1.0, 2.0)
    pair = align(a, b)
    assert pair.canvas.pixels.shape == (30, 40)
    np.testing.assert_array_equal(pair.a, a.pixels)
    np.testing.assert_array_equal(pair.b, b.pixels)


def test_offset_origins_place_each_cell_at_its_world_coordinate():
    a = _map(20, 20, 0.1, 0.0, 0.0)
    b = _map(10, 30, 0.1, 1.5, -0.5)
    canvas = union_canvas(a, b)
    assert (canvas.origin_x, canvas.origin_y) == (0.0, -0.5)
    assert (canvas.width, canvas.height) == (45, 25)
    # a wall cell in each map, at distinct world points
    a.pixels[a.world_to_cell(0.25, 1.75)] = OCCUPIED
    b.pixels[b.world_to_cell(4.05, -0.45)] = OCCUPIED
    pair = align(a, b)
    on_a = pair.image(pair.a)
    on_b = pair.image(pair.b)
    assert on_a.value_at(0.25, 1.75) == OCCUPIED
    assert on_b.value_at(4.05, -0.45) == OCCUPIED
    # outside each map the canvas is unknown
    assert on_a.value_at(4.05, -0.45) == UNKNOWN
    assert on_b.value_at(0.25, 1.75) == UNKNOWN
    assert np.count_nonzero(pair.a != UNKNOWN) == a.pixels.size
    assert np.count_nonzero(pair.b != UNKNOWN) == b.pixels.size


def test_a_map_whole_cells_off_the_canvas_lands_cell_for_cell():
    rng = np.random.default_rng(2)
    a = MapImage(rng.integers(0, 256, (23, 31), dtype=np.uint8), 0.05, -1.2, 0.35)
    b = _map(40, 50, 0.05, -1.5, -0.4, UNKNOWN)  # 6 cells left of a, 15 below, a inside it
    placed = align(a, b).a
    top = 40 - 15 - 23  # image rows count from the top
    np.testing.assert_array_equal(placed[top : top + 23, 6 : 6 + 31], a.pixels)
    assert np.count_nonzero(placed != UNKNOWN) == np.count_nonzero(a.pixels != UNKNOWN)


def test_different_resolutions_use_the_finer_grid_with_nearest_neighbour():
    coarse = MapImage(np.array([[0, 100], [200, 254]], np.uint8), 0.1, 0.0, 0.0)
    fine = _map(4, 4, 0.05, 0.0, 0.0, UNKNOWN)
    pair = align(coarse, fine)
    assert pair.canvas.resolution == 0.05
    expected = np.kron(coarse.pixels, np.ones((2, 2), np.uint8))
    np.testing.assert_array_equal(pair.a, expected)


def test_resampling_a_fine_map_onto_a_coarse_grid_picks_the_cell_under_each_centre():
    fine = MapImage(np.arange(36, dtype=np.uint8).reshape(6, 6), 0.05, 0.0, 0.0)
    coarse = _map(2, 2, 0.15, 0.0, 0.0)
    # coarse centres at 0.075 and 0.225 m fall inside fine cells 1 and 4 (rows count from the top)
    np.testing.assert_array_equal(resample_onto(fine, coarse), fine.pixels[np.ix_([1, 4], [1, 4])])


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.3, -0.2), (0.125, 0.075)])
def test_align_is_symmetric(offset):
    rng = np.random.default_rng(7)
    a = MapImage(rng.integers(0, 256, (16, 12), dtype=np.uint8), 0.05, 0.0, 0.0)
    b = MapImage(rng.integers(0, 256, (8, 20), dtype=np.uint8), 0.1, *offset)
    ab, ba = align(a, b), align(b, a)
    np.testing.assert_array_equal(ab.a, ba.b)
    np.testing.assert_array_equal(ab.b, ba.a)
    assert (ab.canvas.origin_x, ab.canvas.origin_y, ab.canvas.width, ab.canvas.height) == (
        ba.canvas.origin_x,
        ba.canvas.origin_y,
        ba.canvas.width,
        ba.canvas.height,
    )


def test_disjoint_maps_leave_the_gap_unknown():
    a = _map(5, 5, 0.1, 0.0, 0.0)
    b = _map(5, 5, 0.1, 2.0, 0.0)
    pair = align(a, b)
    assert pair.canvas.width == 25
    assert np.all(pair.a[:, 5:] == UNKNOWN)
    assert np.all(pair.b[:, :20] == UNKNOWN)
