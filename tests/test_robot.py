import math

import numpy as np
import pytest

from common.geometry import rectangle
from sim.arena import Arena
from sim.robot import Fleet, OdometryNoise, RobotConfig, integrate

ROOM = Arena([rectangle((0.0, 0.0), (4.0, 4.0))])  # walls at ±2 m
DT = 0.1


def fleet(poses, **config) -> Fleet:
    return Fleet(RobotConfig(**config), np.array(poses, dtype=float), np.random.default_rng(0))


def drive(f: Fleet, speed, turn_rate, steps: int) -> None:
    for _ in range(steps):
        f.step(ROOM, np.asarray(speed, float), np.asarray(turn_rate, float), DT)


def test_noise_free_odometry_follows_the_true_pose():
    f = fleet([[0.0, 0.0, 0.0]])
    drive(f, [0.2], [0.5], 20)
    np.testing.assert_allclose(f.odometry_poses, f.true_poses, atol=1e-12)
    # a constant twist traces a circle of radius v / w: 2 s at 0.5 rad/s turns 1 rad
    assert f.true_poses[0, 2] == pytest.approx(1.0)
    assert math.hypot(*f.true_poses[0, :2]) == pytest.approx(2 * 0.4 * math.sin(0.5), rel=1e-3)


def test_blocked_robot_stays_while_its_odometry_keeps_counting():
    f = fleet([[1.5, 0.0, 0.0]])  # 0.4 m from the wall at x = 2, disc radius 0.1
    drive(f, [0.2], [0.0], 50)  # 1 m of wheel travel
    assert f.true_poses[0, 0] == pytest.approx(1.9, abs=0.021)  # stopped at the wall
    assert f.true_poses[0, 0] < 1.9
    assert f.odometry_poses[0, 0] == pytest.approx(2.5)  # the encoders counted all of it
    assert f.blocked[0] and f.blocked_steps[0] >= 29


def test_robots_pushing_against_each_other_are_both_blocked():
    f = fleet([[-0.15, 0.0, 0.0], [0.15, 0.0, math.pi]])
    drive(f, [0.1, 0.1], [0.0, 0.0], 10)
    gap = np.linalg.norm(f.true_poses[0, :2] - f.true_poses[1, :2])
    assert gap >= 0.2 and gap < 0.25
    assert f.blocked.all()
    assert f.odometry_poses[0, 0] == pytest.approx(-0.15 + 0.1)
    assert f.odometry_poses[1, 0] == pytest.approx(0.15 - 0.1)


def test_turning_in_place_against_a_wall_is_never_blocked():
    f = fleet([[1.895, 0.0, 0.0]])
    drive(f, [0.0], [math.pi / 2], 10)
    assert f.true_poses[0, 2] == pytest.approx(math.pi / 2)
    assert not f.blocked.any()


def test_slip_shortens_the_true_motion_not_the_odometry():
    f = fleet([[-1.0, 0.0, 0.0]], odometry=OdometryNoise(slip_mean=0.1))
    drive(f, [0.1], [0.0], 10)
    assert f.true_poses[0, 0] - -1.0 == pytest.approx(0.09)
    assert f.odometry_poses[0, 0] - -1.0 == pytest.approx(0.10)


def test_encoder_noise_makes_odometry_drift_reproducibly():
    runs = []
    for _ in range(2):
        f = fleet([[-1.0, 0.0, 0.0]], odometry=OdometryNoise(wheel_sigma=0.05))
        drive(f, [0.1], [0.0], 20)
        runs.append(f.odometry_poses.copy())
        assert f.true_poses[0, 0] == pytest.approx(-1.0 + 0.2)  # encoder noise does not move the robot
        assert not np.allclose(f.odometry_poses, f.true_poses)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_inactive_robots_do_not_move_or_block():
    f = fleet([[-0.15, 0.0, 0.0], [0.15, 0.0, 0.0]])
    f.active[1] = False
    drive(f, [0.1, 0.1], [0.0, 0.0], 5)
    assert f.true_poses[0, 0] == pytest.approx(-0.1)
    assert f.true_poses[1, 0] == pytest.approx(0.15)
    assert f.bodies()["segment_owner"].tolist() == [0, 0, 0, 0]


def test_bodies_are_squares_or_circles():
    square = fleet([[1.0, 1.0, math.pi / 4]]).bodies()["segments"]
    corner_distance = np.hypot(square[:, 0] - 1.0, square[:, 1] - 1.0)
    np.testing.assert_allclose(corner_distance, math.sqrt(2) * 0.1)
    assert square[0, 0] == pytest.approx(1.0)  # turned 45°: a corner straight below the centre
    discs = fleet([[1.0, 1.0, 0.0]], footprint="circle", size=0.3).bodies()
    np.testing.assert_allclose(discs["discs"], [[1.0, 1.0, 0.15]])


def test_integrate_wraps_the_heading():
    out = integrate(np.array([[0.0, 0.0, 3.0]]), np.array([0.0]), np.array([0.5]))
    assert out[0, 2] == pytest.approx(3.5 - 2 * math.pi)
