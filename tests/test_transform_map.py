"""A map expressed in another frame: identity, round trip, grid alignment, and RMSD after alignment."""

import math

import cv2
import numpy as np
import pytest

from common.geometry import rectangle, regular_polygon
from common.types import Pose2
from exchange import rmsd
from occupancy import FREE, UNKNOWN, MapImage
from occupancy.canvas import resample_onto
from occupancy.metrics import free_cells, occupied_cells
from occupancy.transform import transform_map
from sim.arena import Arena

RES = 0.05
_HEXAGON = regular_polygon((0.0, 0.0), 2.5, 6, 0.0)
#: A hexagon room with two boxes (no symmetry), nudged so that its truth map's origin is on the grid.
ROOMS = [_HEXAGON + (0.0, RES * round(_HEXAGON[:, 1].min() / RES) - _HEXAGON[:, 1].min())]
BOXES = [rectangle((0.8, 0.5), (0.6, 0.4)), rectangle((-1.05, -0.4), (0.3, 1.2))]


@pytest.fixture(scope="module")
def arena_map() -> MapImage:
    return Arena(ROOMS, BOXES).truth_map(RES)


def test_identity_gives_the_same_pixels(arena_map):
    out = transform_map(arena_map, Pose2(0.0, 0.0, 0.0))
    assert (out.origin_x, out.origin_y, out.resolution) == (arena_map.origin_x, arena_map.origin_y, RES)
    assert np.array_equal(out.pixels, arena_map.pixels)


def test_whole_cell_shift_moves_the_origin_and_keeps_the_pixels(arena_map):
    out = transform_map(arena_map, Pose2(3 * RES, -7 * RES, 0.0))
    assert out.origin_x == pytest.approx(arena_map.origin_x + 3 * RES)
    assert out.origin_y == pytest.approx(arena_map.origin_y - 7 * RES)
    assert np.array_equal(out.pixels, arena_map.pixels)


def test_output_lies_on_the_target_grid_and_within_the_diagonal(arena_map):
    out = transform_map(arena_map, Pose2(0.123, -0.071, 0.61))
    for origin in (out.origin_x, out.origin_y):
        assert origin / RES == pytest.approx(round(origin / RES), abs=1e-6)
    diagonal = math.hypot(arena_map.width, arena_map.height)
    assert max(out.width, out.height) <= math.ceil(diagonal) + 1
    # a point of the input lands where the pose says
    x, y = 0.8, 0.5  # a box centre: occupied edges around, the box inside is not free
    tx, ty = Pose2(0.123, -0.071, 0.61).transform_points(np.array([[x, y]]))[0]
    assert out.value_at(tx, ty) == arena_map.value_at(x, y)


def test_round_trip_restores_every_cell_away_from_value_edges(arena_map):
    pose = Pose2(0.31, -0.17, 0.9)
    back = transform_map(transform_map(arena_map, pose), pose.inverse())
    restored = resample_onto(back, arena_map)
    # two nearest-neighbour lookups are each off by at most half a cell diagonal: cells whose 5×5
    # neighbourhood holds one value must come back exactly
    uniform = np.ones_like(arena_map.pixels, bool)
    for value in np.unique(arena_map.pixels):
        inside = cv2.erode((arena_map.pixels == value).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        uniform &= ~((arena_map.pixels == value) & ~inside)
    assert uniform.sum() > 0.7 * uniform.size
    assert np.array_equal(restored[uniform], arena_map.pixels[uniform])
    assert np.mean(restored != arena_map.pixels) < 0.03


def test_the_same_map_in_a_quarter_turned_frame_aligns_to_rmsd_zero(arena_map):
    """The map's pixels turned a quarter (``np.rot90``: the same map in a frame turned by 90°), put back."""
    h = arena_map.height
    turned = MapImage(np.rot90(arena_map.pixels).copy(), RES, 1.0, -0.5)
    into_turned = Pose2(turned.origin_x + arena_map.origin_y + h * RES, turned.origin_y - arena_map.origin_x, math.pi / 2)
    aligned = transform_map(turned, into_turned.inverse())
    assert rmsd(turned, arena_map) > 40.0
    assert rmsd(aligned, arena_map) == 0.0
    assert np.array_equal(aligned.pixels, arena_map.pixels)
    assert (aligned.origin_x, aligned.origin_y) == pytest.approx((arena_map.origin_x, arena_map.origin_y))


def test_the_same_room_drawn_in_a_turned_frame_aligns_within_resampling_noise(arena_map):
    """The arena rendered in a frame turned by ``pose`` (another robot's frame), put back by ``pose``: far
    closer than a one-cell misplacement, and no farther than nearest-neighbour resampling noise allows."""
    pose = Pose2(0.42, -0.26, 2.1)
    inverse = pose.inverse()
    turned = Arena([inverse.transform_points(r) for r in ROOMS], [inverse.transform_points(b) for b in BOXES]).truth_map(RES)
    aligned = transform_map(turned, pose)
    one_cell_off = MapImage(arena_map.pixels, RES, arena_map.origin_x + RES, arena_map.origin_y)
    resampled_twice = transform_map(transform_map(arena_map, inverse), pose)
    assert rmsd(resampled_twice, arena_map) < 0.3 * rmsd(one_cell_off, arena_map)
    assert rmsd(aligned, arena_map) < 0.75 * rmsd(one_cell_off, arena_map)
    assert rmsd(aligned, arena_map) < 0.6 * rmsd(turned, arena_map)
    both = _known_in_both(aligned, arena_map)
    assert both.sum() > 5000
    assert np.mean(free_cells(_on(aligned, arena_map))[both] == free_cells(arena_map.pixels)[both]) > 0.95


def test_unknown_fills_what_the_rotated_input_does_not_cover():
    square = MapImage(np.full((20, 20), FREE, np.uint8), RES, 0.0, 0.0)
    out = transform_map(square, Pose2(0.0, 0.0, math.pi / 4))
    assert (out.pixels == UNKNOWN).any() and (out.pixels == FREE).any()
    assert set(np.unique(out.pixels)) <= {FREE, UNKNOWN}
    assert np.count_nonzero(out.pixels == FREE) == pytest.approx(400, rel=0.05)  # area kept


def _on(m: MapImage, grid: MapImage) -> np.ndarray:
    return resample_onto(m, grid)


def _known_in_both(a: MapImage, grid: MapImage) -> np.ndarray:
    pa = _on(a, grid)
    return (free_cells(pa) | occupied_cells(pa)) & (free_cells(grid.pixels) | occupied_cells(grid.pixels))
