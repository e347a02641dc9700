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
