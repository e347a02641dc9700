"""`graphslam robot`: configuration, random-walk decisions, back-off, status, files, and two robots end to end.

The end-to-end test runs two `graphslam robot` processes on fake devices (a fake RVR
carrying a fake X4, on pty pairs, driven by this test process) talking Zenoh over
loopback, with the camera replaced by the stand-in that sees a robot periodically.
Mid-run robot 0's lidar is unplugged and plugged back, and robot 1's RVR falls asleep.
"""

from __future__ import annotations

import io
import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from common.settings import ConfigError, load_config
from common.types import Odometry, Pose2, Scan
from exchange import InProcessBus
from graphslam.trajectory import read_tum
from hardware.driving import ExternalCommands, LidarRandomWalk, tank_from_twist
from hardware.fakes import FakeRobot, SegmentWorld
from hardware.odometry_stitch import OdometryStitcher
from hardware.robot_config import BehaviourSection, ReconnectConfig, RobotConfig
from hardware.runtime import RobotRuntime
from hardware.status import ScanRate, Status, format_status
from hardware.supervision import Backoff, DeviceLink
from node.config import NodeConfig
from node.outputs import write_robot
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage
from tests.robot_harness import (
    deviceless_config,
    free_port,
    graphslam,
    read_summary,
    robot_config,
    wait_for,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "hardware" / "examples"


# --------------------------------------------------------------------------- configuration


def test_shipped_examples_load_and_describe_a_four_robot_swarm():
    single = load_config(RobotConfig, EXAMPLES / "robot.yaml")
    configs = [load_config(RobotConfig, EXAMPLES / f"rvr{i}.yaml") for i in range(4)]
    for c in (single, *configs):  # the thesis' maxUrange, set explicitly (the grid's default is 30 m)
        assert c.grid.max_usable_range == pytest.approx(0.4)
    assert [c.robot.id for c in configs] == [0, 1, 2, 3]
    assert len({c.robot.initial_pose for c in configs}) == 4
    assert all(c.protocol.swarm_ids == [0, 1, 2, 3] and c.protocol.threshold == 8.0 for c in configs)
    for c in configs:  # each robot connects to the three others, never to itself
        assert len(c.zenoh.endpoints) == 3
        assert all(c.zenoh.listen[0].split(":")[-1] == e.split(":")[-1] for e in c.zenoh.endpoints)
    assert len({tuple(sorted(c.zenoh.endpoints)) for c in configs}) == 4


def test_a_robot_keeps_its_message_epoch_beside_its_maps_unless_told_otherwise(tmp_path):
    """A Pi has no RTC: without a persisted epoch a restart before NTP could sort below its last session."""
    config = load_config(RobotConfig, overrides={"output": {"directory": str(tmp_path / "out")}, "camera": {"mode": "never"}})
    epochs = []
    for _ in range(2):  # a start, then a restart
        RobotRuntime(config, transport=InProcessBus().endpoint(0)).node.close()
        epochs.append(int((tmp_path / "out" / "epoch").read_text()))
    assert epochs[1] > epochs[0] >= time.time_ns() // 1000 - 60 * 10**6


def test_the_node_sections_keep_their_owners_defaults_and_depthai_stays_unloaded():
    code = (
        "import sys; from hardware.robot_config import RobotConfig; c = RobotConfig(); "
        "print(c.protocol.map_update_interval, c.camera.mode, 'depthai' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.split() == ["2.0", "oakd", "False"]
    node = NodeConfig()
    config = RobotConfig()
    assert (config.slam, config.grid, config.protocol, config.swarm) == (node.slam, node.grid, node.protocol, node.swarm)


@pytest.mark.parametrize(
    "overlay, message",
    [
        ({"lidar": {"prot": "/dev/ttyUSB1"}}, "lidar.prot: Extra inputs are not permitted"),
        ({"rvr": {"wake_delay": 1.0}}, "rvr.wake_delay: Extra inputs are not permitted"),
        ({"swarm": {"pose_source": "gps"}}, "swarm.pose_source"),
        ({"robot": {"id": 7}, "protocol": {"swarm_ids": [0, 1]}}, "robot.id 7 is not in protocol.swarm_ids"),
        ({"camera": {"mode": "webcam"}}, "camera.mode"),
        ({"behaviour": {"walk": {"turn_min": 3.0, "turn_max": 1.0}}}, "turn_min"),
        ({"camera": {"oakd": {"detector": {"min_red_pixels": 0}}}}, "camera.oakd.detector.min_red_pixels"),
    ],
)
def test_bad_settings_are_one_line_config_errors(tmp_path, overlay, message):
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(overlay))
    with pytest.raises(ConfigError, match=None) as err:
        load_config(RobotConfig, path)
    assert message in str(err.value) and "\n" not in str(err.value)


# --------------------------------------------------------------------------- pure parts


def test_backoff_doubles_up_to_the_cap_and_resets():
    backoff = Backoff(ReconnectConfig(initial_s=0.5, factor=2.0, max_s=5.0))
    assert [backoff.next() for _ in range(6)] == [0.5, 1.0, 2.0, 4.0, 5.0, 5.0]
    backoff.reset()
    assert backoff.next() == 0.5


def test_tank_command_from_a_body_twist():
    assert tank_from_twist(0.5, 0.0, 0.2, 1.0) == pytest.approx((0.5, 0.5))
    left, right = tank_from_twist(0.0, 2.0, 0.2, 1.0)  # in place, counter-clockwise: right wheel forward
    assert left == pytest.approx(-0.2) and right == pytest.approx(0.2)
    left, right = tank_from_twist(1.5, 5.0, 0.2, 1.0)  # saturated: scaled together, curvature kept
    assert max(abs(left), abs(right)) == pytest.approx(1.0)
    assert right / left == pytest.approx((1.5 + 0.5) / (1.5 - 0.5))


def _scan(ranges) -> Scan:
    n = len(ranges)
    return Scan(0.0, np.asarray(ranges, float), -math.pi, 2 * math.pi / n, 0.12, 10.0)


def test_random_walk_drives_straight_when_clear_and_turns_in_place_at_an_obstacle():
    walk = LidarRandomWalk(BehaviourSection(seed=0), np.random.default_rng(0))
    n = 360  # beam i at -pi + i deg: beam 180 points straight ahead, beam 0 behind
    clear = np.full(n, np.nan)  # no return anywhere: nothing in the way
    left, right = walk.wheels(_scan(clear), 0.1)
    assert left == right == pytest.approx(0.15)

    behind = clear.copy()
    behind[:20] = 0.2
    assert walk.wheels(_scan(behind), 0.1) == pytest.approx((0.15, 0.15))

    ahead = clear.copy()
    ahead[170:190] = 0.2  # a wall 0.2 m ahead, inside the 0.35 m threshold
    left, right = walk.wheels(_scan(ahead), 0.1)
    assert left == pytest.approx(-right) and abs(left) > 0  # turning in place
    for _ in range(100):  # the turn (at most pi at pi/2 rad/s) ends, then straight on again
        left, right = walk.wheels(_scan(clear), 0.1)
        if left == right:
            break
    assert (left, right) == pytest.approx((0.15, 0.15))


def test_external_commands_hold_then_time_out_and_skip_bad_lines():
    now = [100.0]
    commands = ExternalCommands(timeout_s=0.5, clock=lambda: now[0])
    assert commands.wheels() == (0.0, 0.0)
    for line in ("0.3 0.4\n", "fast please\n", "\n", "nan 1\n", "2.0,-3\n"):
        commands.feed_line(line)
    assert commands.wheels() == (1.0, -1.0)  # clipped to -1..1
    assert (commands.commands, commands.bad_lines) == (2, 2)
    now[0] += 0.6
    assert commands.wheels() == (0.0, 0.0)


def test_odometry_continues_across_rvr_sessions():
    stitcher = OdometryStitcher()
    first = [stitcher.add(Odometry(t, Pose2(0.1 * t, 0.0, 0.05 * t))) for t in range(5)]
    p = first[-1].pose
    assert (p.x, p.y, p.theta) == pytest.approx((0.4, 0.0, 0.2))  # the first session is passed through
    stitcher.new_session()  # the RVR woke up again: its locator restarted at zero
    again = stitcher.add(Odometry(10.0, Pose2(0.0, 0.0, 0.0)))
    assert (again.pose.x, again.pose.y, again.pose.theta) == pytest.approx((0.4, 0.0, 0.2))
    on = stitcher.add(Odometry(11.0, Pose2(1.0, 0.0, 0.0)))  # 1 m forward in the new session's frame
    assert (on.pose.x, on.pose.y) == pytest.approx((0.4 + math.cos(0.2), math.sin(0.2)))
    assert on.stamp == 11.0


def test_scan_rate_and_status_line():
    rate = ScanRate(window_s=2.0)
    for k in range(31):
        rate.add(10.0 + 0.1 * k)
    assert rate.rate(13.0) == pytest.approx(10.0)
    assert rate.rate(20.0) == 0.0
    line = format_status(Status(3, 12.4, 9.87, 42, 5, 2, 1, {"lidar": True, "rvr": False}))
    for part in ("robot 3", "9.9 Hz", "keyframes 42", "maps in 5 accepted 2", "peers 1", "lidar up", "rvr DOWN"):
        assert part in line
    assert "\n" not in line


def test_device_link_streams_reconnects_with_backoff_and_drops_oldest_when_full():
    class Dead(Exception):
        pass

    attempts = []

    def open_():
        attempts.append(time.monotonic())
        if len(attempts) in (1, 3):
            raise Dead("unplugged")

    def stream():
        yield from range(5)
        if len(attempts) < 4:
            raise Dead("link lost")
        stop.wait()

    stop = threading.Event()
    link = DeviceLink("dev", open_, stream, lambda: None, (Dead,), ReconnectConfig(initial_s=0.01, max_s=0.05), stop, 4)
    link.start()
    deadline = time.monotonic() + 5
    while not (link.up and len(attempts) >= 4) and time.monotonic() < deadline:
        time.sleep(0.01)
    stop.set()
    link.join(2)
    assert len(attempts) == 4 and link.sessions == 2
    assert link.failures == 3 and link.last_error == "unplugged"
    assert link.dropped == 6 and link.drain() == [1, 2, 3, 4]  # 10 streamed into a queue of 4


def test_a_robot_writes_map_server_maps_with_renderings_the_trajectory_and_its_summary(tmp_path):
    pixels = np.full((40, 60), UNKNOWN, np.uint8)
    pixels[10:30, 10:50] = FREE
    pixels[10, 10:50] = OCCUPIED
    image = MapImage(pixels, 0.05, -1.0, -0.5)
    trajectory = [(0.0, Pose2(-0.5, 0.0, 0.0)), (0.1, Pose2(0.5, 0.2, 0.1))]
    write_robot(tmp_path, None, image, trajectory, {"saves": 1})
    write_robot(tmp_path, image, image, trajectory[:1], {"saves": 2})  # again, over the old files
    loaded = MapImage.load(tmp_path / "global_map.yaml")
    assert np.array_equal(loaded.pixels, pixels) and (loaded.origin_x, loaded.origin_y) == (-1.0, -0.5)
    assert (tmp_path / "global_map.png").stat().st_size > 0 and (tmp_path / "map.png").stat().st_size > 0
    assert len(read_tum(tmp_path / "trajectory.tum")[0]) == 1
    assert json.loads((tmp_path / "summary.json").read_text()) == {"saves": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == [  # no staged leftovers; each save a new image version
        "global_map.1.pgm", "global_map.2.pgm", "global_map.png", "global_map.yaml", "map.1.pgm", "map.png", "map.yaml",
        "summary.json", "trajectory.tum",
    ]


def test_cli_reports_a_bad_config_in_one_line_with_exit_code_2(tmp_path):
    from typer.testing import CliRunner

    from cli.app import app

    bad = tmp_path / "robot.yaml"
    bad.write_text("robot: {id: 4}\nprotocol: {swarm_ids: [0, 1, 2, 3]}\n")
    for args in (["robot", "--config", str(bad)], ["robot", "--config", str(tmp_path / "missing.yaml")]):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2
        assert result.output.startswith("error: ") and result.output.count("\n") == 1


# --------------------------------------------------------------------------- end to end


def _distance_to_segments(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest of the segments (x0, y0, x1, y1)."""
    a, b = segments[None, :, :2], segments[None, :, 2:]
    t = np.clip(np.sum((points[:, None] - a) * (b - a), -1) / np.sum((b - a) ** 2, -1), 0.0, 1.0)
    return np.linalg.norm(points[:, None] - (a + t[..., None] * (b - a)), axis=-1).min(axis=1)


@pytest.mark.slow  # about 28 s of real time
def test_two_robots_drive_map_exchange_and_survive_an_unplugged_lidar(tmp_path):
    starts = [Pose2(2.0, -1.2, 0.0), Pose2(-2.0, 1.2, math.pi)]  # 1 m from a wall, facing it
    robots = [
        FakeRobot(p, x4_link=str(tmp_path / f"x4-{i}"), rvr_link=str(tmp_path / f"rvr-{i}"), seed=10 * i)
        for i, p in enumerate(starts)
    ]
    for robot in robots:
        robot.start()
    ports = [free_port(), free_port()]
    outs = [tmp_path / "out0", tmp_path / "out1"]
    configs = [robot_config(tmp_path, i, p, ports) for i, p in enumerate(starts)]
    logs = [tmp_path / "robot0.log", tmp_path / "robot1.log"]
    procs = [graphslam(logs[0], "robot", "--config", str(configs[0]), "--duration", "24"),
             graphslam(logs[1], "robot", "--config", str(configs[1]))]  # robot 1 is stopped by SIGTERM
    try:
        wait_for(lambda: all(read_summary(out)["runtime"]["scans"] >= 30 for out in outs), 20)
        robots[0].x4.unplug()
        robots[1].rvr.sleep()  # streaming stops: the runtime must notice and wake it again
        wait_for(lambda: not read_summary(outs[0])["devices"]["lidar"]["up"], 5)
        scans_while_down = read_summary(outs[0])["runtime"]["scans"]
        for name in ("map.yaml", "global_map.yaml", "trajectory.tum"):
            assert (outs[0] / name).stat().st_size > 0  # the map survives the unplugged lidar
        assert MapImage.load(outs[0] / "map.yaml").pixels.size and MapImage.load(outs[0] / "global_map.yaml").pixels.size
        time.sleep(1.5)
        assert read_summary(outs[0])["runtime"]["scans"] == scans_while_down
        robots[0].x4.replug()
        wait_for(lambda: read_summary(outs[0])["runtime"]["scans"] > scans_while_down + 20, 10)
        wait_for(lambda: read_summary(outs[1])["devices"]["rvr"]["sessions"] >= 2, 10)
        assert procs[0].wait(timeout=30) == 0, logs[0].with_suffix(".err").read_text()
        procs[1].send_signal(signal.SIGTERM)
        assert procs[1].wait(timeout=30) == 0, logs[1].with_suffix(".err").read_text()
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
        for robot in robots:
            robot.stop()

    assert "robot 0:" in logs[0].with_suffix(".out").read_text()
    assert "keyframes" in logs[0].with_suffix(".err").read_text()  # the status line, a line every few seconds off a terminal
    final = [read_summary(out) for out in outs]
    lidar0 = final[0]["devices"]["lidar"]
    assert lidar0["sessions"] >= 2 and lidar0["failures"] >= 1
    for i, (stats, robot) in enumerate(zip(final, robots)):
        # they drive: the fake RVR moved (a random walk in a small room may end near its start), and the
        # SLAM estimate followed it
        truth = robot.rvr.pose
        assert robot.rvr.path_length > 1.0
        estimate = Pose2(*stats["pose"])
        assert estimate.distance(truth) < 0.3
        stamps, poses = read_tum(outs[i] / "trajectory.tum")
        assert len(stamps) == stats["runtime"]["scans"] - stats["runtime"]["scans_dropped_by_slam"]
        # they map
        local = MapImage.load(outs[i] / "map.yaml")
        rows, cols = np.nonzero(local.pixels == OCCUPIED)
        assert len(rows) >= 5 and (local.pixels == FREE).sum() >= 50  # sparse: 0.4 m usable range (maxUrange)
        walls = SegmentWorld.room_with_box().segments
        assert _distance_to_segments(np.column_stack(local.cell_to_world(rows, cols)), walls).max() < 0.1
        # they exchange, and accept per the gate
        agent = stats["agent"]
        assert agent["maps_sent"] >= 5 and agent["received"] >= 5
        assert agent["accepted"] >= 1 and agent["per_source"][str(1 - i)]["received"] == agent["received"]
        decisions = agent["decisions"]
        assert decisions[0]["reason"] == "first_message" and decisions[0]["accepted"]
        for d in decisions[1:]:
            assert d["accepted"] == (d["rmsd"] >= 8.0)
        glob = MapImage.load(outs[i] / "global_map.yaml")
        assert glob.pixels.shape != local.pixels.shape or not np.array_equal(glob.pixels, local.pixels)


def test_a_robot_whose_slam_never_started_still_relays_received_maps(tmp_path):
    from exchange import AgentConfig, InProcessBus, SwarmAgent

    bus = InProcessBus()
    runtime = RobotRuntime(deviceless_config(tmp_path, camera={"mode": "always", "detect_interval_s": 0.01}),
                           transport=bus.endpoint(0))
    peer = SwarmAgent(1, AgentConfig(swarm_ids=[0, 1]), bus.endpoint(1))
    pixels = np.full((20, 20), FREE, np.uint8)
    pixels[0] = OCCUPIED
    peer.set_pose(0.0, 0.6, 0.5, 0.0)
    peer.set_local_map(0.0, MapImage(pixels, 0.05, 0.0, 0.0))
    for _ in range(3):  # no lidar: the runtime shares a pose (its initial one) and an empty local map
        runtime.step(timeout_s=0.01)
        bus.deliver_due(math.inf)
    assert runtime.node.local_map is None and runtime.node.global_map is None
    assert not runtime.node.perceive(0.0)  # nothing to send yet
    peer.perceive(1.0)
    bus.deliver_due(math.inf)
    time.sleep(0.02)
    runtime.step(timeout_s=0.01)  # G = R: the received map, relayed on the next sighting
    bus.deliver_due(math.inf)
    assert runtime.node.protocol_stats()["accepted"] == 1
    assert np.array_equal(runtime.node.global_map.pixels, pixels)
    assert runtime.counts["maps_published"] >= 1 and peer.stats.received >= 1
    stats = runtime.shutdown()
    out = tmp_path / "out"
    assert MapImage.load(out / "global_map.yaml").pixels.shape == (20, 20)
    assert not (out / "map.yaml").exists()
    assert stats["runtime"]["scans"] == 0 and stats["agent"]["accepted"] == 1


def test_missing_devices_are_retried_while_the_robot_keeps_running(tmp_path):
    from exchange import InProcessBus

    runtime = RobotRuntime(deviceless_config(tmp_path, camera={"mode": "oakd"}), transport=InProcessBus().endpoint(0))
    stats = runtime.run(duration_s=1.5, status_stream=io.StringIO())
    devices = stats["devices"]
    for name in ("lidar", "rvr", "camera"):
        assert devices[name]["sessions"] == 0 and devices[name]["failures"] >= 2
    assert "no-x4" in devices["lidar"]["last_error"] and "no-rvr" in devices["rvr"]["last_error"]
    assert "no OAK device" in devices["camera"]["last_error"]
    assert (tmp_path / "out" / "summary.json").exists()
