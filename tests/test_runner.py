import numpy as np
import pytest

from occupancy.canvas import resample_onto
from occupancy.metrics import free_cells
from sim.measures import measure
from sim.runner import run
from sim.scenario import ScenarioError, load_scenario
from tests.tiny_swarm import tiny_run_file, tiny_spec


def _numbers(result):
    m = measure(result)
    for timing in ("wall_time_s", "cpu_time_s", "real_time_factor"):
        m.pop(timing)
    return m


def test_meeting_robots_exchange_maps_and_the_receiver_gains_cells_only_the_sender_saw(tmp_path):
    result = run(tiny_spec(tmp_path), seed=1)
    a, b = result.robots
    assert b.protocol["accepted"] >= 1 and a.protocol["maps_sent"] >= 1
    own = free_cells(resample_onto(b.local_map, b.global_map))
    senders = free_cells(resample_onto(a.local_map, b.global_map))
    gained = free_cells(b.global_map.pixels) & ~own & senders
    assert gained.sum() > 0


def test_same_seed_gives_the_same_numbers_and_another_seed_does_not(tmp_path):
    spec = tiny_spec(tmp_path, steps=150)
    first, again, other = run(spec, 3), run(spec, 3), run(spec, 4)
    assert _numbers(first) == _numbers(again)
    assert np.array_equal(first.robots[0].global_map.pixels, again.robots[0].global_map.pixels)
    assert _numbers(first) != _numbers(other)


def test_a_robot_whose_slam_never_starts_still_receives_and_relays_maps(tmp_path):
    spec = tiny_spec(tmp_path, robots=3, faults={"slam_down": ["rvr1"]})
    result = run(spec, seed=2)
    down = result.robots[1]
    assert not down.slam_enabled and down.local_map is None
    assert down.protocol["accepted"] >= 1 and down.global_map is not None
    assert down.protocol["maps_sent"] >= 1  # it relays G = R
    relayed = [d for r in result.robots if r is not down for d in r.protocol["decisions"] if d["source"] == 1]
    assert relayed


def test_removing_a_robot_mid_run_does_not_stop_the_others(tmp_path):
    spec = tiny_spec(tmp_path, robots=3, faults={"remove": {"rvr0": 100}})
    result = run(spec, seed=1)
    gone, *others = result.robots
    assert gone.removed_at_step == 100
    assert gone.truth.stamps[-1] < 10.0 + 1e-9
    for robot in others:
        assert robot.truth.stamps[-1] == pytest.approx(result.duration, abs=0.5)
    assert sum(r.protocol["accepted"] for r in others) >= 1


def test_with_30_percent_of_messages_dropped_the_swarm_still_shares_maps(tmp_path):
    result = run(tiny_spec(tmp_path, faults={"drop_probability": 0.3}), seed=1)
    assert result.bus["dropped"] > 0
    assert sum(r.protocol["accepted"] for r in result.robots) >= 1


def test_odometry_only_maps_at_the_wheel_odometry_poses(tmp_path):
    result = run(tiny_spec(tmp_path, steps=100, swarm={"pose_source": "odometry"}), seed=1)
    robot = result.robots[0]
    assert robot.slam["pose_source"] == "odometry"
    # like GraphSlam, the first scan sits at the known initial pose; after it the motion is the odometry's
    start, odo0 = robot.estimate.pose(0), robot.odometry.pose(0)
    for i in (5, len(robot.estimate.stamps) - 1):
        moved, odo = start.between(robot.estimate.pose(i)), odo0.between(robot.odometry.pose(i))
        assert (moved.x, moved.y, moved.theta) == pytest.approx((odo.x, odo.y, odo.theta), abs=1e-9)
    assert robot.local_map is not None


def test_slam_every_feeds_every_nth_sweep(tmp_path):
    result = run(tiny_spec(tmp_path, steps=100, swarm={"slam_every": 5}), seed=1)
    assert result.robots[0].slam["scans"] == 20  # 100 sweeps at 10 Hz


def test_builtin_scenarios_load_with_their_settings():
    node = load_scenario("thesis-1").node_config()
    assert node.protocol.threshold == 8.0 and node.grid.max_usable_range == 0.4
    assert node.swarm.publish_interval == 20.0 and node.swarm.slam_every == 5
    assert load_scenario("thesis-2").node_config().protocol.threshold == 4.0


def test_a_slam_down_fault_turns_that_robots_pose_source_off(tmp_path):
    scenario = tiny_spec(tmp_path, robots=3, faults={"slam_down": ["rvr1"]})
    assert [scenario.node_config(rid).swarm.pose_source for rid in range(3)] == ["slam", "off", "slam"]


@pytest.mark.parametrize(
    "sections, message",
    [
        ({"faults": {"slam_down": ["rvr9"]}}, "rvr9"),
        ({"faults": {"remove": {"rvr0": 10_000}}}, "outside"),
        ({"swarm": {"slam_every": 0}}, "slam_every"),
        ({"protocol": {"threshold": -1}}, "threshold"),
        ({"faults": {"drop_probabilty": 0.3}}, "drop_probabilty"),
    ],
)
def test_bad_run_files_raise_scenario_error(tmp_path, sections, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(tiny_run_file(tmp_path, **sections))


def test_unknown_scenario_raises_scenario_error():
    with pytest.raises(ScenarioError, match="no built-in scenario"):
        load_scenario("thesis-99")
