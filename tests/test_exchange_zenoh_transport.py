"""Zenoh transport on loopback: key expressions, the codec on every hop, and two processes.

Run as a script, this file is robot 0 of the two-process test: it connects to
``tcp/127.0.0.1:<port>`` and keeps publishing its pose and its map until killed.
"""

import argparse
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is the optional [zenoh] dependency")

from exchange import AgentConfig, SwarmAgent  # noqa: E402
from exchange.zenoh_transport import ZenohTransport, key_expression  # noqa: E402
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage  # noqa: E402

SWARM = "loopback-test"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _robot0_map(variant: int) -> MapImage:
    """Variant 0: a walled free room; variant 1: the same room half unexplored (RMSD >= 8 apart)."""
    pixels = np.full((60, 60), FREE, np.uint8)
    pixels[0, :] = pixels[-1, :] = OCCUPIED
    if variant:
        pixels[:, 30:] = UNKNOWN
    return MapImage(pixels, 0.05, -1.5, -1.5)


def _wait_for(condition, timeout=20.0, publish=None):
    """Poll ``condition`` (calling ``publish`` before each poll: early puts may precede the link)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if publish is not None:
            publish()
        if condition():
            return True
        time.sleep(0.05)
    return False


def _loopback(robot_id, port, listen):
    """A transport on loopback only: robot 1 listens on ``port``, the others connect to it."""
    return ZenohTransport(
        robot_id,
        swarm_id=SWARM,
        endpoints=[] if listen else [f"tcp/127.0.0.1:{port}"],
        listen=[f"tcp/127.0.0.1:{port}"] if listen else [],
        multicast_scouting=False,
        config_overrides={"scouting/gossip/enabled": False},
    )


def test_key_expressions():
    assert key_expression("swarm", 3, "map") == "graphslam/swarm/3/map"
    assert key_expression("swarm", "*", "pose") == "graphslam/swarm/*/pose"
    with pytest.raises(ValueError):
        ZenohTransport(0, swarm_id="a/b", multicast_scouting=False)


def test_bytes_reach_other_sessions_only():
    port = _free_port()
    a, b = _loopback(1, port, listen=True), _loopback(2, port, listen=False)
    try:
        got_a, got_b = [], []
        a.subscribe(lambda d, sender: got_a.append(("map", d)), lambda d, sender: got_a.append(("pose", d)))
        b.subscribe(lambda d, sender: got_b.append(("map", d)), lambda d, sender: got_b.append(("pose", d)))
        assert _wait_for(lambda: got_a, publish=lambda: b.publish_pose(b"p", 0.0))
        b.publish_map(b"m", 0.0)
        assert _wait_for(lambda: ("map", b"m") in got_a)
        assert got_b == []  # a robot never hears itself
        b.close()
        b.publish_map(b"after close", 1.0)  # a no-op, as on the in-process bus
    finally:
        a.close()
        b.close()


def test_garbage_on_the_map_key_is_a_counted_decode_error():
    port = _free_port()
    receiver = SwarmAgent(1, AgentConfig(swarm_id=SWARM), _loopback(1, port, listen=True))
    sender = _loopback(0, port, listen=False)
    try:
        junk = b"GSWM\x01\x01\x00\x00 junk"  # a valid prefix, then far too short for a map header
        assert _wait_for(lambda: receiver.stats.decode_errors, publish=lambda: sender.publish_map(junk, 0.0))
        assert set(receiver.stats.decode_errors) == {"truncated"}
        assert receiver.stats.ignored["decode_error"] >= 1
        assert receiver.stats.received == 0
    finally:
        receiver.close()
        sender.close()


def _start_robot0(port, variant):
    return subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--port", str(port), "--variant", str(variant)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _stop(process):
    if process.poll() is None:
        process.kill()
    process.wait(timeout=10)


def test_two_processes_on_loopback_survive_a_publisher_restart():
    port = _free_port()
    robot1 = SwarmAgent(1, AgentConfig(swarm_id=SWARM, swarm_ids=[0, 1], key="loopback key"), _loopback(1, port, listen=True))
    robot1.set_pose(0.0, 0.0, 0.0, 0.0)
    robot0 = _start_robot0(port, variant=0)
    try:
        stats = robot1.stats
        assert _wait_for(lambda: stats.accepted == 1), f"robot 0 exit code {robot0.poll()}"
        first = stats.decisions[0]
        assert (first.source, first.accepted, first.reason) == (0, True, "first_message")
        np.testing.assert_array_equal(robot1.received_map.pixels, _robot0_map(0).pixels)
        # the same map again is low-utility (RMSD 0 < 8): rejected, as the thesis' gate says
        assert _wait_for(lambda: stats.per_source[0].rejected >= 1)

        _stop(robot0)  # a crash: no goodbye
        received_before_restart = stats.per_source[0].received
        robot0 = _start_robot0(port, variant=1)  # new process: new session, seq from 0 again
        assert _wait_for(lambda: stats.accepted == 2)
        assert stats.per_source[0].received > received_before_restart
        assert "replayed" not in stats.decode_errors and "stale_session" not in stats.decode_errors
        after_restart = [d for d in stats.decisions if d.accepted][1]
        assert after_restart.source == 0 and after_restart.rmsd >= 8.0
    finally:
        _stop(robot0)
        robot1.close()


def _run_robot0(port: int, variant: int, lifetime: float) -> None:
    config = AgentConfig(swarm_id=SWARM, swarm_ids=[0, 1], key="loopback key")
    agent = SwarmAgent(0, config, _loopback(0, port, listen=False))
    agent.set_local_map(0.0, _robot0_map(variant))
    start = time.monotonic()
    while (now := time.monotonic() - start) < lifetime:
        agent.set_pose(now, 0.5, 0.0, 0.0)
        agent.perceive(now)
        time.sleep(0.1)
    agent.close()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="robot 0 of the loopback Zenoh test")
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--variant", type=int, default=0)
    parser.add_argument("--lifetime", type=float, default=60.0, help="seconds before exiting on its own")
    args = parser.parse_args()
    _run_robot0(args.port, args.variant, args.lifetime)
