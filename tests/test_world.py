import math

import numpy as np
import pytest

from sim.robot import OdometryNoise
from sim.scenario import Scenario, load_scenario
from sim.world import World, WorldError


def short(name: str, steps: int, **changes) -> Scenario:
    return load_scenario(name).model_copy(update={"steps": steps, **changes})


def run(world: World) -> list:
    return list(world.run())


def test_same_seed_same_run_and_other_seed_other_run():
    a, b, c = (World(short("thesis-3", 150), seed) for seed in (1, 1, 2))
    steps_a, steps_b, _ = run(a), run(b), run(c)
    np.testing.assert_array_equal(a.fleet.true_poses, b.fleet.true_poses)
    np.testing.assert_array_equal(steps_a[-1].observations[2].scan.ranges, steps_b[-1].observations[2].scan.ranges)
    assert not np.array_equal(a.fleet.true_poses, c.fleet.true_poses)


def test_lidar_noise_does_not_change_the_trajectories():
    base = short("thesis-1", 150)
    noisier = base.model_copy(update={"lidar": base.lidar.model_copy(update={"range_sigma": 0.05})})
    a, b = World(base, 3), World(noisier, 3)
    run(a), run(b)
    np.testing.assert_array_equal(a.fleet.true_poses, b.fleet.true_poses)


def test_a_scan_reads_the_same_whichever_other_scans_are_read():
    # rays are cast only when a sweep is read: a node taking every fifth sweep must see what it
    # would see if every sweep were read, and the world must go on the same
    every, fifth = World(short("thesis-4", 60), 5), World(short("thesis-4", 60), 5)
    read_all = [[np.array(o.scan.ranges) for o in step.observations] for step in every.run()]
    for k, step in enumerate(fifth.run()):
        if k % 5 == 0:
            for o, ranges in zip(step.observations, read_all[k]):
                np.testing.assert_array_equal(o.scan.ranges, ranges)
    assert read_all[0][0].shape == (505,) and np.isfinite(read_all[0][0]).any()
    np.testing.assert_array_equal(every.fleet.true_poses, fifth.fleet.true_poses)


def test_each_step_reports_odometry_scans_at_the_lidar_rate_and_sightings():
    base = short("thesis-1", 6)
    slow_lidar = base.model_copy(update={"lidar": base.lidar.model_copy(update={"rate": 5.0})})
    steps = run(World(slow_lidar, 0))
    assert [s.step for s in steps] == [1, 2, 3, 4, 5, 6]
    assert [s.stamp for s in steps] == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    has_scan = [all(o.scan is not None for o in s.observations) for s in steps]
    assert has_scan == [False, True, False, True, False, True]
    first = steps[0].observations
    assert [o.robot_id for o in first] == [0, 1, 2, 3, 4]
    assert first[0].odometry.stamp == pytest.approx(0.1)
    assert first[2].sees == (1, 3)  # 0.9 m apart in a line, the camera reaches 1 m
    assert steps[1].observations[0].scan.stamp == pytest.approx(0.2)


def test_robots_stay_in_free_space_and_never_overlap():
    world = World(short("thesis-6", 400), 4)
    radius = world.scenario.robot.collision_radius
    for _ in world.run():
        poses = world.fleet.true_poses
        assert not world.arena.disc_collides(poses[:, :2], radius - 1e-9).any()
        gaps = np.linalg.norm(poses[:, None, :2] - poses[None, :, :2], axis=-1)
        assert gaps[~np.eye(len(poses), dtype=bool)].min() >= 2 * radius - 1e-9
    travelled = np.linalg.norm(world.fleet.true_poses[:, :2] - world.scenario.initial_poses[:, :2], axis=1)
    assert (travelled > 0.3).sum() >= 8  # they explore rather than sit still


def test_noise_free_odometry_equals_the_truth_until_a_robot_is_blocked():
    base = short("thesis-1", 300)
    exact = base.model_copy(update={"robot": base.robot.model_copy(update={"odometry": OdometryNoise()})})
    world = World(exact, 5)
    for _ in world.run():
        unblocked = world.fleet.blocked_steps == 0
        np.testing.assert_allclose(world.fleet.odometry_poses[unblocked], world.fleet.true_poses[unblocked], atol=1e-9)


def test_removed_robots_vanish_and_the_others_go_on():
    world = World(short("thesis-1", 20), 0)
    world.step()
    pose = world.true_pose(2)
    world.remove_robot(2)
    steps = run(world)
    assert world.true_pose(2) == pose
    assert all(2 not in o.sees and o.robot_id != 2 for s in steps for o in s.observations)
    assert world.active_ids == (0, 1, 3, 4)
    with pytest.raises(WorldError):
        world.step()  # the scenario is over
    with pytest.raises(WorldError):
        world.true_pose(9)


def test_initial_and_odometry_poses():
    world = World(load_scenario("thesis-5"), 0)
    assert world.initial_pose(0).y == pytest.approx(3.8)
    assert world.odometry_pose(0) == world.initial_pose(0)
    assert world.names[4] == "rvr4"
    assert world.time == 0.0 and not world.done
    assert math.isclose(world.scenario.duration, 500.0)
