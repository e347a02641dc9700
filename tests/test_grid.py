"""Occupancy grid: ray casting, log-odds updates, growth and map_server export."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from common.types import Pose2, Scan
from occupancy import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridConfig,
    GridError,
    MapImage,
    OccupancyGrid,
    rasterise,
)

RES = 0.05
#: Walls through the middle of a cell row/column, so no hit falls on a cell boundary.
HALF = 2.025


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def room_scan(pose: Pose2, half: float = HALF, beams: int = 720, range_max: float = 80.0) -> Scan:
    """A 360° scan from ``pose`` inside the square room |x|, |y| ≤ ``half``."""
    rel = -math.pi + 2.0 * math.pi * np.arange(beams) / beams
    a = pose.theta + rel
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (half - pose.x) / c, np.where(c < 0, (-half - pose.x) / c, np.inf))
        ty = np.where(s > 0, (half - pose.y) / s, np.where(s < 0, (-half - pose.y) / s, np.inf))
    return Scan(0.0, np.minimum(tx, ty), -math.pi, 2.0 * math.pi / beams, 0.05, range_max)


def scan_of(ranges, angle_min=0.0, angle_increment=0.01, range_min=0.05, range_max=10.0) -> Scan:
    return Scan(0.0, np.asarray(ranges, dtype=float), angle_min, angle_increment, range_min, range_max)


POSES = [
    Pose2(0.0, 0.0, 0.0),
    Pose2(0.3, 0.1, 0.4),
    Pose2(-0.2, 0.3, -1.0),
    Pose2(0.1, -0.35, 2.0),
    Pose2(-0.4, -0.1, 3.0),
]


@pytest.fixture(scope="module")
def room_map() -> MapImage:
    return rasterise(POSES, [room_scan(p) for p in POSES], GridConfig(resolution=RES))


def test_wall_cell_is_occupied_and_the_cells_before_it_free(room_map):
    assert room_map.value_at(HALF, 0.0) == OCCUPIED
    assert room_map.value_at(-HALF, 0.5) == OCCUPIED
    assert room_map.value_at(0.7, HALF) == OCCUPIED
    for x in np.arange(0.025, HALF - 0.04, RES):  # every cell centre from the robot up to the wall
        assert room_map.value_at(x, 0.025) == FREE, x
    assert room_map.value_at(1.0, 1.0) == FREE


def test_outside_the_room_is_unknown(room_map):
    assert room_map.value_at(HALF + 0.1, 0.0) == UNKNOWN
    assert room_map.value_at(0.0, -HALF - 0.3) == UNKNOWN
    assert room_map.pixels[0, 0] == UNKNOWN  # padding border
    assert set(np.unique(room_map.pixels)) == {FREE, OCCUPIED, UNKNOWN}


def test_rows_run_from_max_y_down():
    grid = OccupancyGrid()
    grid.insert_points((0.0, 0.0), [[0.0, 1.025]])
    image = grid.to_map_image()
    rows, cols = np.nonzero(image.pixels == OCCUPIED)
    assert len(rows) == 1
    assert rows[0] < image.height // 2
    x, y = image.cell_to_world(rows[0], cols[0])
    assert (x, y) == pytest.approx((0.025, 1.025))


def test_one_observation_is_occupied_but_not_yet_free():
    """p_hit 0.7 passes the 0.65 threshold at once; p_miss 0.4 needs four passes to get below 0.196."""
    grid = OccupancyGrid()
    grid.insert_scan(Pose2(0.0, 0.0, 0.0), room_scan(Pose2(0.0, 0.0, 0.0)))
    image = grid.to_map_image()
    assert image.value_at(HALF, 0.0) == OCCUPIED
    assert image.value_at(1.0, 0.0) == UNKNOWN
    for _ in range(3):
        grid.insert_scan(Pose2(0.0, 0.0, 0.0), room_scan(Pose2(0.0, 0.0, 0.0)))
    assert grid.to_map_image().value_at(1.0, 0.0) == FREE


def test_each_cell_is_updated_once_per_scan_and_hits_are_not_cleared():
    grid = OccupancyGrid()
    # Every ray crosses the origin cell; the first ray ends in a cell the second passes through.
    grid.insert_points((0.0, 0.0), [[0.525, 0.025], [1.525, 0.025], [0.025, 1.025], [-1.0, -1.0]])
    image = grid.to_map_image(bounds=grid.extent)
    lo = grid.log_odds
    row, col = image.world_to_cell(0.025, 0.025)
    assert lo[row, col] == pytest.approx(logit(0.4))
    row, col = image.world_to_cell(0.525, 0.025)
    assert lo[row, col] == pytest.approx(logit(0.7))
    row, col = image.world_to_cell(1.025, 0.025)
    assert lo[row, col] == pytest.approx(logit(0.4))


def test_log_odds_are_clamped():
    grid = OccupancyGrid(GridConfig(clamp_min=0.12, clamp_max=0.97))
    for _ in range(40):
        grid.insert_points((0.0, 0.0), [[1.025, 0.025]])
    image = grid.to_map_image(bounds=grid.extent)
    row, col = image.world_to_cell(1.025, 0.025)
    assert grid.log_odds[row, col] == pytest.approx(logit(0.97), abs=1e-5)
    row, col = image.world_to_cell(0.525, 0.025)
    assert grid.log_odds[row, col] == pytest.approx(logit(0.12), abs=1e-5)
    assert grid.probabilities()[row, col] == pytest.approx(0.12, abs=1e-5)


def test_a_beam_beyond_the_max_usable_range_only_clears():
    config = GridConfig(max_usable_range=1.0)
    image = rasterise([Pose2(0.0, 0.0, 0.0)] * 5, [room_scan(Pose2(0.0, 0.0, 0.0))] * 5, config)
    assert not (image.pixels == OCCUPIED).any()
    assert image.value_at(0.925, 0.025) == FREE
    assert image.value_at(0.0, 0.925) == FREE
    assert image.value_at(1.3, 0.025) == UNKNOWN
    assert image.value_at(HALF, 0.0) in (None, UNKNOWN)  # outside the exported area is unknown too
    # The same cut applies to raw rays, and within range they still hit.
    grid = OccupancyGrid()
    grid.insert_points((0.0, 0.0), [[3.0, 0.025], [0.025, 0.525]], max_range=1.0)
    image = grid.to_map_image()
    assert image.value_at(3.0, 0.025) in (None, UNKNOWN)
    assert image.value_at(0.975, 0.025) == UNKNOWN  # the cut endpoint cell itself is not cleared
    assert image.value_at(0.025, 0.525) == OCCUPIED


def test_without_a_usable_range_the_scans_range_max_is_used():
    scan = scan_of([0.8, 1.5, np.inf], angle_increment=math.pi / 2, range_max=1.0)
    grid = OccupancyGrid(GridConfig(max_usable_range=None, mark_no_return_free_to=5.0))
    grid.insert_scan(Pose2(0.0, 0.0, 0.0), scan)
    image = grid.to_map_image()
    assert image.value_at(0.825, 0.025) == OCCUPIED  # a return below range_max is a hit
    assert (image.pixels == OCCUPIED).sum() == 1
    x_min, _, _, y_max = grid.observed_extent
    assert y_max == pytest.approx(1.05) and x_min == pytest.approx(-1.0)  # no-return beams cut at 1 m


def test_nan_inf_zero_and_short_ranges_are_ignored():
    grid = OccupancyGrid()
    bad = [np.nan, np.inf, -np.inf, 0.0, -1.0, 0.01, 10.0, 25.0]  # range_min 0.05, range_max 10
    assert grid.insert_scan(Pose2(0.0, 0.0, 0.0), scan_of(bad)) == 0
    assert grid.is_empty
    with pytest.raises(GridError, match="empty"):
        grid.to_map_image()
    assert grid.insert_scan(Pose2(0.0, 0.0, 0.0), scan_of(bad + [1.025], angle_increment=0.0)) == 1
    assert grid.observed_extent == pytest.approx((0.0, 0.0, 1.05, 0.05))


def test_no_return_beams_clear_when_asked():
    scan = scan_of([np.inf, 12.0, np.nan], angle_min=0.0, angle_increment=math.pi / 2)
    grid = OccupancyGrid(GridConfig(mark_no_return_free_to=1.0))
    for _ in range(5):
        assert grid.insert_scan(Pose2(0.0, 0.0, 0.0), scan) == 2
    image = grid.to_map_image()
    assert image.value_at(0.525, 0.025) == FREE  # +inf beam along +x
    assert image.value_at(0.025, 0.525) == FREE  # >= range_max beam along +y
    assert image.value_at(-0.525, 0.025) in (None, UNKNOWN)  # NaN beam along -x stays ignored
    assert not (image.pixels == OCCUPIED).any()


def test_sensor_offset_is_applied_in_the_robot_frame():
    scan = room_scan(Pose2(0.0, 0.0, math.pi / 2))
    a = rasterise([Pose2(0.0, 0.0, math.pi / 2)], [scan])
    b = rasterise([Pose2(0.0, -0.5, math.pi / 2)], [scan], sensor_offset=Pose2(0.5, 0.0, 0.0))
    assert (a.origin_x, a.origin_y) == pytest.approx((b.origin_x, b.origin_y))
    assert np.array_equal(a.pixels, b.pixels)


def test_growing_keeps_every_cell_at_its_world_coordinate():
    grid = OccupancyGrid()
    for pose in POSES:
        grid.insert_scan(pose, room_scan(pose))
    bounds = (-3.0, -3.0, 3.0, 3.0)
    before = grid.to_map_image(bounds)
    extent_before = grid.extent
    far = Pose2(40.0, -25.0, 0.0)
    grid.insert_scan(far, room_scan(Pose2(0.0, 0.0, 0.0)))  # the same room, 47 m away
    assert grid.extent[0] <= extent_before[0] and grid.extent[2] > 40.0 and grid.extent[1] < -25.0
    after = grid.to_map_image(bounds)
    assert np.array_equal(before.pixels, after.pixels)
    full = grid.to_map_image()
    assert full.value_at(HALF, 0.0) == OCCUPIED and full.value_at(40.0 + HALF, -25.0) == OCCUPIED


def test_exported_origins_lie_on_one_lattice():
    a = rasterise([Pose2(0.013, 0.0, 0.0)], [room_scan(Pose2(0.013, 0.0, 0.0))])
    b = rasterise([Pose2(7.31, -3.77, 1.0)], [room_scan(Pose2(0.0, 0.0, 1.0))])
    for image in (a, b):
        for origin in (image.origin_x, image.origin_y):
            assert origin / RES == pytest.approx(round(origin / RES), abs=1e-6)
    grid = OccupancyGrid()
    grid.insert_points((0.0, 0.0), [[1.0, 1.0]])
    image = grid.to_map_image(bounds=(-0.01, -0.01, 0.51, 0.26))
    assert (image.origin_x, image.origin_y) == pytest.approx((-0.05, -0.05))
    assert (image.width, image.height) == (12, 7)


def test_map_server_files_round_trip(tmp_path, room_map):
    yaml_path = room_map.save(tmp_path / "map.yaml")
    meta = yaml.safe_load(yaml_path.read_text())
    assert set(meta) == {"image", "mode", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"}
    assert meta["mode"] == "trinary" and meta["negate"] == 0 and meta["image"] == "map.1.pgm"
    assert meta["occupied_thresh"] == 0.65 and meta["free_thresh"] == 0.196
    assert meta["origin"] == pytest.approx([room_map.origin_x, room_map.origin_y, 0.0])
    assert (tmp_path / "map.1.pgm").read_bytes().startswith(b"P5")
    loaded = MapImage.load(yaml_path)
    assert np.array_equal(loaded.pixels, room_map.pixels)
    assert loaded.resolution == room_map.resolution
    assert (loaded.origin_x, loaded.origin_y) == (room_map.origin_x, room_map.origin_y)


def test_bad_input_raises_grid_error():
    grid = OccupancyGrid()
    with pytest.raises(GridError, match="N×2"):
        grid.insert_points((0.0, 0.0), [1.0, 2.0, 3.0])
    with pytest.raises(GridError, match="origin"):
        grid.insert_points((np.nan, 0.0), [[1.0, 1.0]])
    with pytest.raises(GridError, match="hit_mask"):
        grid.insert_points((0.0, 0.0), [[1.0, 1.0]], hit_mask=[True, False])
    with pytest.raises(GridError, match="finite"):
        grid.insert_scan(Pose2(math.nan, 0.0, 0.0), room_scan(Pose2(0.0, 0.0, 0.0)))
    with pytest.raises(GridError, match="one pose per scan"):
        rasterise([Pose2(0.0, 0.0, 0.0)], [])
    with pytest.raises(GridError, match="max_cells"):
        OccupancyGrid(GridConfig(max_cells=10_000)).insert_points((0.0, 0.0), [[1e4, 1e4]])
    with pytest.raises(GridError, match="bounds"):
        grid.to_map_image(bounds=(1.0, 0.0, 0.0, 1.0))
    assert grid.insert_points((0.0, 0.0), [[np.nan, 1.0], [np.inf, 0.0]]) == 0  # non-finite rows skipped
    assert grid.is_empty


def test_config_rejects_thresholds_that_cannot_be_reached():
    with pytest.raises(ValidationError):
        GridConfig(clamp_min=0.3)  # above free_thresh: no cell could ever be free
    with pytest.raises(ValidationError):
        GridConfig(p_miss=0.6)
    with pytest.raises(ValidationError):
        GridConfig(unknown_option=1)
    assert GridConfig.model_validate(GridConfig().model_dump()) == GridConfig()


@settings(max_examples=60, deadline=None)
@given(
    ox=st.floats(-3.0, 3.0),
    oy=st.floats(-3.0, 3.0),
    ex=st.floats(-3.0, 3.0),
    ey=st.floats(-3.0, 3.0),
)
@example(ox=0.0, oy=0.0, ex=0.0, ey=-1.9)  # the origin just below a cell edge: float32 samples skipped a cell
@example(ox=0.0, oy=0.0, ex=0.0, ey=1.9)
def test_a_ray_clears_a_connected_chain_of_cells_along_its_segment(ox, oy, ex, ey):
    grid = OccupancyGrid()
    grid.insert_points((ox, oy), [[ex, ey]])
    image = grid.to_map_image(bounds=grid.extent)
    lo = grid.log_odds
    end_row, end_col = image.world_to_cell(ex, ey)
    assert lo[end_row, end_col] == pytest.approx(logit(0.7))
    assert (lo > 0).sum() == 1
    rows, cols = np.nonzero(lo < 0)
    start_row, start_col = image.world_to_cell(ox, oy)
    if (start_row, start_col) == (end_row, end_col):
        assert len(rows) == 0
        return
    cells = set(zip(rows.tolist(), cols.tolist()))
    assert (int(start_row), int(start_col)) in cells
    # Every cleared cell touches the segment (its centre within half a cell diagonal).
    x, y = image.cell_to_world(rows, cols)
    p, d = np.array([ox, oy]), np.array([ex - ox, ey - oy])
    t = np.clip(((np.column_stack((x, y)) - p) @ d) / (d @ d), 0.0, 1.0)
    dist = np.hypot(*(np.column_stack((x, y)) - (p + t[:, None] * d)).T)
    assert (dist <= RES * math.sqrt(0.5) + 1e-6).all()
    # The cleared cells and the endpoint form one 8-connected chain from the origin cell.
    chain = cells | {(int(end_row), int(end_col))}
    seen, todo = set(), [(int(start_row), int(start_col))]
    while todo:
        r, c = todo.pop()
        if (r, c) in seen:
            continue
        seen.add((r, c))
        todo.extend((r + i, c + j) for i in (-1, 0, 1) for j in (-1, 0, 1) if (r + i, c + j) in chain)
    assert seen == chain
