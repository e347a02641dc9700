import math

import numpy as np
import pytest

from common.geometry import rectangle
from sim.arena import Arena
from sim.lidar import Lidar, LidarConfig
from sim.robot import Fleet, RobotConfig

ROOM = Arena([rectangle((0.0, 0.0), (4.0, 4.0))])  # walls at ±2 m
EXACT = dict(range_sigma=0.0, zero_fraction=0.0)


def sweep(config: LidarConfig, poses, seed=0):
    poses = np.array(poses, dtype=float)
    fleet = Fleet(RobotConfig(), poses, np.random.default_rng(0))
    occluders = ROOM.occluders.with_bodies(**fleet.bodies())
    return Lidar(config, np.random.default_rng(seed)).sweep(1.5, poses, np.arange(len(poses)), occluders)


def test_defaults_are_the_ydlidar_x4_at_10_hz():
    scan = sweep(LidarConfig(), [[0.0, 0.0, 0.0]])[0]
    assert len(scan.ranges) == 505
    assert scan.angle_min == pytest.approx(-math.pi)
    assert scan.angle_increment * 505 == pytest.approx(2 * math.pi)
    assert (scan.range_min, scan.range_max) == (0.12, 10.0)
    assert scan.stamp == 1.5
    assert LidarConfig().rate == 10.0


def test_ranges_are_in_the_robot_frame_counter_clockwise():
    config = LidarConfig(beams=4, angle_min=0.0, **EXACT)  # forward, left, back, right
    scan = sweep(config, [[1.0, 0.5, math.pi / 2]])[0]  # facing +y
    np.testing.assert_allclose(scan.ranges, [1.5, 3.0, 2.5, 1.0], rtol=1e-6)
    points = scan.points()
    assert points[1] == pytest.approx([0.0, 3.0], abs=1e-6)  # the far wall on the robot's left


def test_other_robots_are_seen_and_the_own_body_is_not():
    config = LidarConfig(beams=4, angle_min=0.0, **EXACT)
    scans = sweep(config, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert scans[0].ranges[0] == pytest.approx(0.9, rel=1e-6)  # the other's square body
    assert scans[1].ranges[2] == pytest.approx(0.9, rel=1e-6)
    assert scans[0].ranges[1] == pytest.approx(2.0, rel=1e-6)  # not the own body at 0.1 m


def test_too_close_reads_zero_and_nothing_in_range_reads_inf():
    config = LidarConfig(beams=4, angle_min=0.0, range_max=1.0, **EXACT)
    scan = sweep(config, [[1.9, 1.5, 0.0]])[0]  # 0.1 m from the wall ahead, below range_min
    assert scan.ranges[0] == 0.0
    assert np.isinf(scan.ranges[2])  # the far wall is 3.9 m away, beyond range_max
    assert scan.ranges[1] == pytest.approx(0.5, rel=1e-6)
    assert np.isinf(scan.ranges[3])
    assert scan.valid_mask().tolist() == [False, True, False, False]


def test_about_a_fifth_of_the_readings_are_zeros_clustered_on_the_right():
    scans = sweep(LidarConfig(), [[0.0, 0.0, 0.0]], seed=4)
    scans += sweep(LidarConfig(), [[0.5, -0.5, 1.0]], seed=5)
    for scan in scans:
        zeros = scan.ranges == 0.0
        assert 0.15 < zeros.mean() < 0.25
        bearings = scan.angles[zeros]
        assert np.angle(np.exp(1j * bearings).mean()) == pytest.approx(-math.pi / 2, abs=0.05)
        assert np.abs(bearings + math.pi / 2).max() < 0.25 * math.pi  # all inside one sector


def test_range_noise_is_gaussian_with_the_configured_sigma():
    exact = sweep(LidarConfig(zero_fraction=0.0, range_sigma=0.0), [[0.0, 0.0, 0.0]])[0].ranges
    noisy = sweep(LidarConfig(zero_fraction=0.0, range_sigma=0.02), [[0.0, 0.0, 0.0]])[0].ranges
    error = noisy.astype(float) - exact
    assert abs(error.mean()) < 0.004
    assert error.std() == pytest.approx(0.02, rel=0.15)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        LidarConfig(range_min=2.0, range_max=1.0)
    with pytest.raises(ValueError):
        LidarConfig(beams=0)
