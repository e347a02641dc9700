"""The thesis' merge (equal-weight blend + radius-1 median) and the RMSD distance, on hand-built maps."""

import numpy as np
import pytest
from sewar.full_ref import rmse

from exchange import merge, rmsd
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage


def _trinary(rng, shape):
    return rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], np.uint8), size=shape, p=[0.6, 0.1, 0.3])


def _stripes(values, width=6, height=20):
    """Vertical stripes ``width`` cells wide, one per value."""
    return np.repeat(np.array([values], np.uint8), width, axis=1).repeat(height, axis=0)


def _assert_half_way(merged, a, b):
    """Every merged cell is the equal-weight mean of the two (aligned) inputs, rounded either way."""
    mean = (a.astype(np.float64) + b) / 2
    assert np.abs(merged.astype(np.float64) - mean).max() <= 0.5


def test_merge_blends_each_cell_half_and_half():
    #             occupied+unknown  free+free  free+occupied  unknown+unknown  occupied+occupied  free+unknown
    a = _stripes([OCCUPIED, FREE, FREE, UNKNOWN, OCCUPIED, FREE])
    b = _stripes([UNKNOWN, FREE, OCCUPIED, UNKNOWN, OCCUPIED, UNKNOWN])
    merged = merge(MapImage(a, 0.05, 1.0, -2.0), MapImage(b, 0.05, 1.0, -2.0))
    assert (merged.resolution, merged.origin_x, merged.origin_y) == (0.05, 1.0, -2.0)
    assert merged.pixels.shape == a.shape and merged.pixels.dtype == np.uint8
    middle = merged.pixels[10, 3::6].tolist()  # stripe centres, far from any edge
    assert middle[0] in (102, 103)  # a wall nobody else saw: half-way grey, no longer "occupied" (<= 89)
    assert middle[1:5] == [FREE, 127, UNKNOWN, OCCUPIED]
    assert middle[5] in (229, 230)
    # straight boundaries between uniform regions survive the median: the whole map is the blend
    _assert_half_way(merged.pixels, a, b)


def test_the_median_removes_a_speck_and_keeps_a_one_cell_wall():
    a = np.full((15, 15), FREE, np.uint8)
    a[7, 10] = OCCUPIED  # a lone speck one map saw
    a[:, 3] = OCCUPIED  # a one-cell-thick wall both maps saw
    b = np.full((15, 15), FREE, np.uint8)
    b[:, 3] = OCCUPIED
    merged = merge(MapImage(a, 0.05, 0.0, 0.0), MapImage(b, 0.05, 0.0, 0.0)).pixels
    assert merged[7, 10] == FREE  # 127 after the blend, alone among 254s: filtered out
    assert (merged[:, 3] == OCCUPIED).all()
    assert (np.delete(merged, 3, axis=1) == FREE).all()


def _offset_pair():
    """A (free, 1 m x 1 m at the origin, a wall along its top y = 1 edge) and B (occupied, 1 m x 1 m
    at (0.5, -0.3)), 0.1 m cells, and both drawn by hand on their union canvas [0, 1.5] x [-0.3, 1.0]:
    13 rows x 15 columns, row 0 at y = 1.0, unknown wherever a map has no cell."""
    a = MapImage(np.full((10, 10), FREE, np.uint8), 0.1, 0.0, 0.0)
    a.pixels[0, :] = OCCUPIED  # row 0: the max-y edge, y in [0.9, 1.0]
    b = MapImage(np.full((10, 10), OCCUPIED, np.uint8), 0.1, 0.5, -0.3)
    a_on_canvas = np.full((13, 15), UNKNOWN, np.uint8)
    a_on_canvas[0:10, 0:10] = FREE  # y in [0, 1]: rows 0-9; x in [0, 1]: columns 0-9
    a_on_canvas[0, 0:10] = OCCUPIED
    b_on_canvas = np.full((13, 15), UNKNOWN, np.uint8)
    b_on_canvas[3:13, 5:15] = OCCUPIED  # y in [-0.3, 0.7]: rows 3-12; x in [0.5, 1.5]: columns 5-14
    return a, b, a_on_canvas, b_on_canvas


def test_maps_with_different_origins_land_at_their_metric_place():
    a, b, a_on_canvas, b_on_canvas = _offset_pair()
    merged = merge(a, b)
    assert merged.resolution == 0.1
    assert (merged.origin_x, merged.origin_y) == pytest.approx((0.0, -0.3))
    assert merged.pixels.shape == (13, 15)
    _assert_half_way(merged.pixels, a_on_canvas, b_on_canvas)
    assert merged.value_at(0.75, 0.35) == 127  # seen by both: free against occupied
    assert merged.value_at(0.25, 0.85) in (229, 230)  # only a: free against unknown
    assert merged.value_at(0.25, 0.95) in (102, 103)  # only a: its wall against unknown
    assert merged.value_at(1.25, -0.15) in (102, 103)  # only b: occupied against unknown
    assert merged.value_at(1.25, 0.85) == UNKNOWN  # neither: canvas padding
    assert merged.value_at(0.25, -0.15) == UNKNOWN
    np.testing.assert_array_equal(merge(b, a).pixels, merged.pixels)


def test_a_coarser_map_is_resampled_onto_the_finer_grid():
    coarse = np.full((6, 6), FREE, np.uint8)
    coarse[:, 3:] = OCCUPIED  # x >= 0.3 m
    a = MapImage(coarse, 0.1, 0.0, 0.0)
    b = MapImage(np.full((12, 12), FREE, np.uint8), 0.05, 0.0, 0.0)
    merged = merge(a, b)
    assert (merged.resolution, merged.pixels.shape) == (0.05, (12, 12))
    assert (merged.pixels[:, :6] == FREE).all() and (merged.pixels[:, 6:] == 127).all()


def test_rmsd_of_a_map_with_itself_is_zero():
    rng = np.random.default_rng(4)
    a = MapImage(_trinary(rng, (30, 40)), 0.05, -1.0, 2.0)
    assert rmsd(a, a) == 0.0
    assert rmsd(a, MapImage(a.pixels.copy(), 0.05, -1.0, 2.0)) == 0.0


def test_rmsd_of_offset_maps_is_rmse_on_the_hand_aligned_canvas():
    a, b, a_on_canvas, b_on_canvas = _offset_pair()
    expected = rmse(a_on_canvas, b_on_canvas)
    assert rmsd(a, b) == pytest.approx(expected, rel=1e-12)
    assert rmsd(b, a) == pytest.approx(expected, rel=1e-12)
    # by hand: 35 cells free/occupied (254), 55 free/unknown (49), 10 + 65 occupied/unknown (205), 30 unknown
    assert expected == pytest.approx(np.sqrt((35 * 254**2 + 55 * 49**2 + 75 * 205**2) / 195))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rmsd_equals_sewar_rmse_on_aligned_inputs(seed):
    rng = np.random.default_rng(seed)
    a = _trinary(rng, (50, 70))
    b = rng.integers(0, 256, (50, 70), dtype=np.uint8)
    assert rmsd(MapImage(a, 0.05, 0.0, 0.0), MapImage(b, 0.05, 0.0, 0.0)) == pytest.approx(rmse(a, b), rel=1e-12)


@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (7, 1), (2, 3), (64, 48), (301, 211)])
def test_the_fast_median_is_skimages_disk_1_median_cell_for_cell(shape):
    from skimage.filters import median
    from skimage.morphology import disk

    from exchange.merge import median_disk1

    rng = np.random.default_rng(sum(shape))
    for image in (rng.integers(0, 256, shape, dtype=np.uint8), _trinary(rng, shape)):
        np.testing.assert_array_equal(median_disk1(image), median(image, disk(1)))


def _room(origin_x, origin_y, height=40, width=40, resolution=0.05):
    return MapImage(np.full((height, width), FREE, np.uint8), resolution, origin_x, origin_y)


def _draw_wall(image, y, x_from, x_to):
    """A one-cell-thick horizontal wall at world height ``y`` (survives the radius-1 median)."""
    for x in np.arange(x_from, x_to, image.resolution / 2):
        image.pixels[image.world_to_cell(x, y)] = OCCUPIED


def test_maps_with_different_origins_merge_on_the_shared_wall():
    a = _room(0.0, 0.0)  # covers [0, 2] x [0, 2]
    b = _room(1.0, 0.5)  # covers [1, 3] x [0.5, 2.5]
    _draw_wall(a, 1.52, 1.0, 2.0)
    _draw_wall(b, 1.52, 1.0, 3.0)
    merged = merge(a, b)
    assert (merged.origin_x, merged.origin_y, merged.width, merged.height) == (0.0, 0.0, 60, 50)
    assert merged.value_at(1.52, 1.52) == OCCUPIED  # wall seen by both, same world cell
    assert merged.value_at(1.52, 1.0) == FREE  # free for both
    only_a = merged.value_at(0.5, 0.2)  # free in a, not covered by b: half-way between free and unknown
    assert only_a in (229, 230)
    assert merged.value_at(0.5, 2.3) == UNKNOWN  # covered by neither


def test_merge_is_symmetric():
    rng = np.random.default_rng(3)
    a = MapImage(_trinary(rng, (40, 30)), 0.05, 0.0, 0.0)
    b = MapImage(rng.integers(0, 256, (25, 50), dtype=np.uint8), 0.1, -0.7, 0.35)
    ab, ba = merge(a, b), merge(b, a)
    np.testing.assert_array_equal(ab.pixels, ba.pixels)
    assert (ab.origin_x, ab.origin_y, ab.resolution) == (ba.origin_x, ba.origin_y, ba.resolution)


def test_rmsd_counts_uncovered_cells_as_unknown():
    a = _room(0.0, 0.0, height=10, width=10, resolution=0.1)
    b = _room(0.5, 0.0, height=10, width=10, resolution=0.1)
    # union 15 x 10 cells: 50 overlap (0), 50 + 50 free against unknown (254 - 205 = 49)
    assert rmsd(a, b) == pytest.approx(np.sqrt(100 * 49**2 / 150))
    assert rmsd(a, b) == rmsd(b, a)
    assert rmsd(a, a) == 0.0


def test_keep_occupied_keeps_a_wall_only_one_map_has_seen():
    from exchange.merge import merge
    from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage

    a = np.full((9, 9), FREE, np.uint8)
    a[:, 4] = OCCUPIED  # a wall across a's map
    b = np.full((9, 9), UNKNOWN, np.uint8)
    b[:, :2] = FREE  # b saw only the left edge, and free there
    ma, mb = MapImage(a, 0.05, 0.0, 0.0), MapImage(b, 0.05, 0.0, 0.0)
    thesis = merge(ma, mb)
    kept = merge(ma, mb, keep_occupied=True)
    assert thesis.pixels[4, 4] > 89  # the thesis' blend turns the wall grey: no longer occupied
    assert kept.pixels[4, 4] == OCCUPIED
    assert kept.pixels[4, 0] == thesis.pixels[4, 0]  # observations on both sides still blend
    assert np.array_equal(merge(mb, ma, keep_occupied=True).pixels, kept.pixels)
