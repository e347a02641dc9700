import math

import numpy as np
import pytest

from common.types import Pose2
from graphslam.correlative import _correlate, correlative_search
from tests.synthetic import box, cast

TRUE = Pose2(-1.0, 0.5, 0.3)


def scan_points(walls: np.ndarray, pose: Pose2) -> np.ndarray:
    angles = -math.pi + 2 * math.pi / 360 * np.arange(360)
    r = cast(pose, angles, walls)
    ok = np.isfinite(r)
    return np.column_stack((r[ok] * np.cos(angles[ok]), r[ok] * np.sin(angles[ok])))


def reference(walls: np.ndarray, poses: list[Pose2]) -> np.ndarray:
    return np.vstack([p.transform_points(scan_points(walls, p)) for p in poses])


def test_finds_a_pose_metres_and_degrees_off_with_a_unique_peak():
    from tests.synthetic import WALLS

    ref = reference(WALLS, [Pose2(-2.5, -1.5, 0.0), Pose2(2.5, 0.0, 1.0)])
    prior = TRUE.compose(Pose2(1.2, -0.8, -0.35))  # 1.4 m and 20° off
    match = correlative_search(scan_points(WALLS, TRUE), ref, prior, 2.0, 0.5)
    assert match.pose.distance(TRUE) < 0.1
    assert abs(match.pose.theta - TRUE.theta) < math.radians(1.5)
    assert match.score > 0.8 and match.ambiguity < 0.8


def test_a_corridor_is_ambiguous_along_its_axis():
    corridor = np.array([(-30.0, -1.0, 30.0, -1.0), (-30.0, 1.0, 30.0, 1.0)])
    pose = Pose2(0.0, 0.0, 0.0)
    ref = reference(corridor, [Pose2(-4.0, 0.0, 0.0), Pose2(4.0, 0.0, 0.0)])
    points = scan_points(corridor, pose)
    points = points[np.hypot(points[:, 0], points[:, 1]) < 8.0]  # a range-limited scan sees a featureless tube
    match = correlative_search(points, ref, Pose2(0.5, 0.2, 0.05), 3.0, 0.2)
    assert abs(match.pose.y) < 0.1  # across the corridor it is sure
    assert match.ambiguity > 0.95  # along it, any place fits


def test_a_room_with_a_distinct_box_is_not_ambiguous():
    walls = np.array(box(0.0, 0.0, 8.0, 5.0) + box(2.0, 1.0, 0.6, 0.6))
    ref = reference(walls, [Pose2(-2.0, -1.0, 0.0), Pose2(1.0, -1.5, 0.5)])
    truth = Pose2(-0.5, -0.5, 0.2)
    match = correlative_search(scan_points(walls, truth), ref, truth.compose(Pose2(0.6, 0.4, 0.1)), 1.5, 0.3)
    assert match.pose.distance(truth) < 0.15 and match.ambiguity < 0.9  # within the 0.1 m lattice; ICP refines


def test_too_few_points_give_no_match():
    assert correlative_search(np.zeros((5, 2)), np.zeros((50, 2)), Pose2(0.0, 0.0, 0.0), 1.0, 0.1) is None


@pytest.mark.parametrize(
    "count, spread, w",
    [(6, 80, 2), (400, 8, 5)],  # a few points over a wide raster: looked up; many in a small one: matchTemplate
    ids=["lookup", "match-template"],
)
def test_both_ways_of_scoring_the_shifts_give_the_sums_of_the_field(count, spread, w):
    rng = np.random.default_rng(3)
    field = rng.random((spread + 2 * w + 10, spread + 2 * w + 10)).astype(np.float32)
    cells = rng.integers(0, spread, (count, 2)) + w + 5  # column, row; every shift stays inside the field
    expected = np.zeros((2 * w + 1, 2 * w + 1))
    for dy in range(-w, w + 1):
        for dx in range(-w, w + 1):
            expected[dy + w, dx + w] = field[cells[:, 1] + dy, cells[:, 0] + dx].astype(float).sum()
    np.testing.assert_allclose(_correlate(field, cells, w), expected, rtol=1e-5)
