"""On the robot with ``protocol.frames: unknown``: the settings, whose a sighting is, sightings from the fake
camera into the node, and two `graphslam robot` processes on fake devices that find each other's frame."""

from __future__ import annotations

import io
import math
import signal

import pytest
import yaml

from common.settings import ConfigError, load_config
from common.types import Pose2
from exchange import InProcessBus
from hardware.detection import sole_peer
from hardware.fakes import FakeCamera, FakeSwarm, SegmentWorld
from hardware.robot_config import RobotConfig
from hardware.runtime import RobotRuntime
from tests.robot_harness import deviceless_config, free_port, graphslam, read_summary, robot_config, wait_for


@pytest.mark.parametrize("swarm_ids, heard, expected", [
    ([0, 1], [], 1),  # the one other robot listed
    ([0, 1, 2], [2], 2),  # several listed, one heard
    ([0, 1, 2], [1, 2], None),  # two candidates: cannot tell
    ([0, 1, 2], [], None),
    ([0, 1, 2], [7], None),  # a peer that is not listed is nobody
    (None, [3], 3),
    (None, [3, 4], None),
    ([0], [], None),  # alone
])
def test_a_sighting_is_the_sole_possible_peers(swarm_ids, heard, expected):
    assert sole_peer(0, swarm_ids, heard) == expected


@pytest.mark.parametrize("overlay, message", [
    ({"protocol": {"frames": "unknown"}, "robot": {"initial_pose": [1.0, 0.0, 0.0]}},
     "robot.initial_pose must be 0, 0, 0 with protocol.frames: unknown"),
    ({"camera": {"mode": "fake"}}, "camera.link"),
    ({"camera": {"identity": "colour"}}, "camera.identity"),
])
def test_unknown_frames_start_at_the_origin_and_a_fake_camera_needs_its_port(tmp_path, overlay, message):
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(overlay))
    with pytest.raises(ConfigError) as err:
        load_config(RobotConfig, path)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_unknown_frames_load_with_the_origin_as_start():
    config = RobotConfig.model_validate({"protocol": {"frames": "unknown"}, "robot": {"id": 1}})
    assert config.protocol.frames == "unknown" and config.robot.initial_pose == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("identity, unidentified", [("sole_peer", False), ("none", True)])
def test_fake_camera_sightings_reach_the_node_with_the_identity_rule(tmp_path, identity, unidentified):
    camera = FakeCamera(SegmentWorld.room_with_box(), lambda: Pose2(-2.0, 0.0, 0.0), lambda: [Pose2(-1.0, -0.3, 0.0)])
    camera.start()
    try:
        config = deviceless_config(tmp_path, camera={"mode": "fake", "link": camera.path, "detect_interval_s": 0.05,
                                                     "identity": identity})
        runtime = RobotRuntime(config, transport=InProcessBus().endpoint(0))
        stats = runtime.run(duration_s=1.5, status_stream=io.StringIO())
    finally:
        camera.stop()
    counts, camera_stats = stats["runtime"], stats["devices"]["camera"]
    assert counts["sightings"] >= 8 and counts["robots_in_view"] >= 8  # every 0.05 s for 1.5 s, less start-up
    assert counts["unidentified"] == (counts["sightings"] if unidentified else 0)
    assert stats["agent"]["sightings"] == counts["sightings"]  # frames: shared, the agent only counts them
    assert (camera_stats["sessions"], camera_stats["failures"]) == (1, 0)
    assert camera_stats["driver"]["sightings"] >= counts["sightings"]
    assert camera_stats["driver"]["bad_lines"] == 0


def _confirmed(summary: dict, peer: int) -> bool:
    agent = summary["agent"]
    confirmed = any(c["source"] == peer for c in agent["frame_confirmations"])
    return confirmed and agent["per_source"][str(peer)]["accepted"] >= 1


@pytest.mark.slow  # about 45 s of real time (the robots must meet often enough)
def test_two_robots_that_do_not_know_where_the_other_started_find_its_frame_and_take_its_map(tmp_path):
    starts = [Pose2(-1.5, -1.0, 0.2), Pose2(1.0, -0.5, math.pi)]  # 2.5 m apart, each in the other's view
    fakes = FakeSwarm(starts, tmp_path)
    fakes.start()
    ports = [free_port(), free_port()]
    overlay = lambda i: {  # noqa: E731
        "protocol": {"frames": "unknown"},
        "camera": {"mode": "fake", "link": str(tmp_path / f"camera-{i}"), "detect_interval_s": 0.2},
        "grid": {"max_usable_range": 3.0},  # maps dense enough to match
    }
    origin = Pose2(0.0, 0.0, 0.0)  # what each robot believes: it starts at the origin of its own frame
    configs = [robot_config(tmp_path, i, origin, ports, overlay(i)) for i in range(2)]
    outs = [tmp_path / "out0", tmp_path / "out1"]
    logs = [tmp_path / "robot0.log", tmp_path / "robot1.log"]
    procs = [graphslam(logs[i], "robot", "--config", str(configs[i])) for i in range(2)]
    try:
        wait_for(lambda: any(_confirmed(read_summary(outs[i]), 1 - i) for i in range(2)), 90)
        for proc, log in zip(procs, logs):
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=30) == 0, log.with_suffix(".err").read_text()
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
        fakes.stop()
    final = [read_summary(out) for out in outs]
    for i, summary in enumerate(final):
        runtime = summary["runtime"]
        assert runtime["sightings"] >= 10 and runtime["unidentified"] == 0  # two robots: the sole peer is known
        assert summary["agent"]["sightings"] == runtime["sightings"]
        assert summary["devices"]["camera"]["driver"]["bad_lines"] == 0
    confirming = [i for i in range(2) if _confirmed(final[i], 1 - i)]
    assert confirming
    for i in confirming:
        truth = starts[i].between(starts[1 - i])  # the peer's start pose in this robot's frame
        frame = final[i]["agent"]["frames"]["peers"][str(1 - i)]["T"]
        assert math.hypot(frame["x"] - truth.x, frame["y"] - truth.y) < 0.2, (frame, truth)
        assert abs(math.remainder(frame["theta"] - truth.theta, math.tau)) < math.radians(6), (frame, truth)
