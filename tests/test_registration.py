import math

import numpy as np
import pytest

from common.types import Pose2
from graphslam.registration import (
    PointMap,
    Registrar,
    RegistrationConfig,
    voxel_downsample,
)
from tests.synthetic import scan_at


@pytest.fixture
def registrar():
    return Registrar(RegistrationConfig())


def map_from(pose: Pose2, cfg: RegistrationConfig) -> PointMap:
    m = PointMap(cfg, radius=60.0)
    m.add(pose.transform_points(scan_at(pose, 0.0).points()))
    return m


def test_recovers_known_motion_in_synthetic_room(registrar):
    start, end = Pose2(-1.0, 0.0, 0.1), Pose2(-0.7, 0.15, 0.25)
    target = map_from(start, registrar.config)
    points = registrar.prepare(scan_at(end, 1.0).points())
    guess = end.compose(Pose2(0.08, -0.06, 0.05))  # odometry-like error
    result = registrar.align(points, target, guess)
    assert result.ok
    assert result.pose.distance(end) < 0.01
    assert abs(result.pose.theta - end.theta) < math.radians(0.5)
    assert result.fitness > 0.9


def test_information_is_symmetric_positive_definite(registrar):
    pose = Pose2(0.5, 0.5, 0.0)
    target = map_from(pose, registrar.config)
    result = registrar.align(registrar.prepare(scan_at(pose, 1.0).points()), target, pose)
    info = result.information
    assert np.allclose(info, info.T)
    assert np.all(np.linalg.eigvalsh(info) > 0)


def test_fails_on_unrelated_scan(registrar):
    target = map_from(Pose2(-3.0, -2.0, 0.0), registrar.config)
    # a scan of a different place, placed far from the map's content
    far = Pose2(-3.0, -2.0, 0.0).compose(Pose2(0.0, 0.0, 0.0))
    points = registrar.prepare(scan_at(Pose2(3.5, 2.0, 2.5), 1.0).points())
    result = registrar.align(points, target, far)
    assert not result.ok


def test_too_few_points_is_a_failed_registration(registrar):
    target = map_from(Pose2(0.0, 0.0, 0.0), registrar.config)
    result = registrar.align(np.zeros((3, 2)), target, Pose2(0.0, 0.0, 0.0))
    assert not result.ok and result.fitness == 0.0


def test_voxel_downsample_keeps_one_point_per_voxel_in_order():
    pts = np.array([[0.01, 0.01], [0.02, 0.02], [0.5, 0.5], [0.51, 0.52], [0.03, 0.0]])
    out = voxel_downsample(pts, 0.1)
    assert out.tolist() == [[0.01, 0.01], [0.5, 0.5]]


def test_voxel_downsample_keeps_the_first_point_of_every_voxel_in_scan_order():
    rng = np.random.default_rng(4)
    pts = rng.uniform(-3.0, 3.0, (500, 2))
    first: dict[tuple[int, int], int] = {}
    for i, key in enumerate(map(tuple, np.floor(pts / 0.25).astype(int))):
        first.setdefault(key, i)
    assert voxel_downsample(pts, 0.25).tolist() == pts[sorted(first.values())].tolist()


def test_one_batch_of_points_builds_the_same_map_as_one_add_per_scan():
    """The premise of rebuilding local maps and submaps in one add: KISS-ICP inserts points in order."""
    cfg = RegistrationConfig(max_points_per_voxel=3)
    poses = [Pose2(-1.0 + 0.3 * i, 0.1 * i, 0.05 * i) for i in range(8)]
    clouds = [p.transform_points(scan_at(p, 0.0).points()) for p in poses]
    one_by_one, batch = PointMap(cfg, radius=60.0), PointMap(cfg, radius=60.0)
    for cloud in clouds:
        one_by_one.add(cloud)
    batch.add(np.vstack(clouds))
    assert len(batch.points()) < sum(map(len, clouds))  # voxels filled up: the order decided what was kept
    np.testing.assert_array_equal(one_by_one.points(), batch.points())


def test_information_is_that_of_the_map_at_registration_even_when_asked_later(registrar):
    """The information is computed on first use; a map that grew since must not change it."""
    pose = Pose2(0.5, 0.5, 0.0)
    points = registrar.prepare(scan_at(pose, 1.0).points())
    guess = pose.compose(Pose2(0.03, -0.02, 0.01))
    target = map_from(pose, registrar.config)
    at_once = registrar.align(points, target, guess).information
    later = registrar.align(points, target, guess)
    target.add(Pose2(-2.0, 1.0, 0.5).transform_points(scan_at(Pose2(-2.0, 1.0, 0.5), 0.0).points()))
    assert later.fitness > 0.9 and np.all(np.linalg.eigvalsh(at_once) > 0)
    np.testing.assert_array_equal(later.information, at_once)
    assert not np.array_equal(registrar.align(points, target, guess).information, at_once)  # the grown map differs


def test_refine_moves_the_guess_as_align_does_and_leaves_it_without_enough_points(registrar):
    start, end = Pose2(-1.0, 0.0, 0.1), Pose2(-0.7, 0.15, 0.25)
    target = map_from(start, registrar.config)
    points = registrar.prepare(scan_at(end, 1.0).points())
    guess = end.compose(Pose2(0.08, -0.06, 0.05))
    refined = registrar.refine(points, target, guess)
    assert refined == registrar.align(points, target, guess).pose and refined.distance(end) < 0.01
    assert registrar.refine(points[:3], target, guess) == guess
