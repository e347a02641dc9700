"""The protocol with ``frames: unknown``: peers' maps ignored until their frame is confirmed, then moved into ours."""

import math

import numpy as np
import pytest

from common.types import Pose2, Sighting
from exchange import (
    AgentConfig,
    InProcessBus,
    MapMessage,
    PoseMessage,
    SwarmAgent,
    encode,
)
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage
from occupancy.transform import transform_map

#: robot 1's start pose in robot 0's frame (what robot 0 must find)
PEER_FRAME = Pose2(0.35, -0.25, math.radians(40.0))


def _room() -> MapImage:
    """A 4 × 4 m room with an irregular inner wall, so matching it is unambiguous."""
    rng = np.random.default_rng(3)
    pixels = np.full((80, 80), UNKNOWN, np.uint8)
    pixels[5:75, 5:75] = FREE
    pixels[5, 5:75] = pixels[74, 5:75] = OCCUPIED
    pixels[5:75, 5] = pixels[5:75, 74] = OCCUPIED
    pixels[30:50, 40] = OCCUPIED
    pixels[20, 20:35] = OCCUPIED
    pixels[rng.integers(8, 72, 25), rng.integers(8, 72, 25)] = OCCUPIED
    return MapImage(pixels, 0.05, -2.0, -2.0)


def _peer_path(t: float) -> Pose2:
    """Robot 1's pose in its own frame: 0.9 m out along its x axis and back in 16 s, weaving a little."""
    return Pose2(0.45 * (1.0 - math.cos(math.pi * t / 8.0)), 0.1 * math.sin(math.pi * t / 8.0), 0.2 * math.sin(math.pi * t / 8.0))


def _setup(threshold: float = 8.0, clock=None):
    bus = InProcessBus()
    agent = SwarmAgent(0, AgentConfig(frames="unknown", threshold=threshold), bus.endpoint(0), clock=clock)
    room = _room()
    agent.set_pose(0.0, 0.0, 0.0, 0.0)
    agent.set_local_map(0.0, room)
    return bus, bus.endpoint(1), agent, room


def _pose_message(stamp: float, seq: int, clock_offset: float = 0.0) -> bytes:
    p = _peer_path(stamp)
    return encode(PoseMessage(1, seq, stamp + clock_offset, p.x, p.y, p.theta, "swarm", session=1))


def _meet(bus, peer, agent, seconds: float = 16.0, wrong_every: int = 0, clock_offset: float = 0.0, now=None) -> None:
    """Robot 1 drives and shares its pose (2 Hz); robot 0, standing at its origin, sees it (4 Hz).

    ``wrong_every``: every so many sightings name robot 1 but point somewhere else (a reflection).
    ``clock_offset``: robot 1's clock minus robot 0's; ``now``: robot 0's clock, set here as time passes.
    """
    seq = 0
    for k in range(int(seconds * 4) + 1):
        stamp = 0.25 * k
        if now is not None:
            now[0] = stamp + 0.01  # 10 ms delivery delay
        if k % 2 == 0:
            seq += 1
            peer.publish_pose(_pose_message(stamp, seq, clock_offset), stamp)
            bus.deliver_due(stamp)
        seen = PEER_FRAME.compose(_peer_path(stamp))
        rng, bearing = math.hypot(seen.x, seen.y), math.atan2(seen.y, seen.x)
        if wrong_every and k % wrong_every == 0:
            rng, bearing = rng + 0.6, bearing + 0.8
        agent.add_sighting(Sighting(stamp, 1, rng, bearing), Pose2(0.0, 0.0, 0.0))
    seq += 1
    peer.publish_pose(_pose_message(seconds + 0.5, seq), seconds + 0.5)  # brackets the last sightings
    bus.deliver_due(seconds + 0.5)


def _send(bus, peer, image: MapImage, stamp: float, seq: int) -> None:
    peer.publish_map(encode(MapMessage(1, seq, stamp, image, "swarm", 1)), stamp)
    bus.deliver_due(stamp)


def test_a_peer_map_is_ignored_until_its_frame_is_known():
    bus, peer, agent, room = _setup()
    peer.publish_pose(_pose_message(0.0, 1), 0.0)
    bus.deliver_due(0.0)
    _send(bus, peer, transform_map(room, PEER_FRAME.inverse()), 0.5, 100)
    stats = agent.stats_snapshot()
    assert stats["ignored"] == {"frame_unknown": 1}
    assert stats["frames"]["peers"]["1"]["status"] == "unknown"
    assert agent.received_map is None


def test_an_identical_map_in_a_rotated_frame_has_rmsd_near_zero_after_alignment():
    bus, peer, agent, room = _setup()
    _meet(bus, peer, agent)
    in_peer_frame = transform_map(room, PEER_FRAME.inverse())  # what robot 1 would hold of the same room
    _send(bus, peer, in_peer_frame, 17.0, 100)
    _send(bus, peer, in_peer_frame, 18.0, 101)
    stats = agent.stats_snapshot()
    first, second = stats["decisions"]
    assert first["reason"] == "first_message" and first["accepted"]
    assert second["reason"] == "rmsd<threshold" and not second["accepted"]
    assert second["rmsd"] < 3.0  # the same room: only cells resampled twice differ
    confirmation = stats["frame_confirmations"][-1]
    assert confirmation["source"] == 1
    assert math.hypot(confirmation["x"] - PEER_FRAME.x, confirmation["y"] - PEER_FRAME.y) < 0.05
    assert abs(confirmation["theta"] - PEER_FRAME.theta) < math.radians(1.5)
    # the merge happened in robot 0's frame: the received map's walls lie on the room's walls
    received = agent.received_map
    cols, rows = np.meshgrid(np.arange(80), np.arange(80))
    x, y = room.cell_to_world(rows.ravel(), cols.ravel())
    r, c = received.world_to_cell(x, y)
    inside = (r >= 0) & (r < received.height) & (c >= 0) & (c < received.width)
    walls = room.pixels.ravel()[inside] == OCCUPIED
    assert (received.pixels[r[inside], c[inside]][walls] < 100).mean() > 0.9


def test_sightings_that_point_elsewhere_are_counted_and_do_not_confirm_a_wrong_frame():
    bus, peer, agent, room = _setup()
    _meet(bus, peer, agent, wrong_every=8)
    frames = agent.stats_snapshot()["frames"]
    assert frames["peers"]["1"]["outliers"] >= 3
    _send(bus, peer, transform_map(room, PEER_FRAME.inverse()), 17.0, 100)
    confirmations = agent.stats_snapshot()["frame_confirmations"]
    assert confirmations, "the consistent majority still confirms"
    c = confirmations[-1]
    assert math.hypot(c["x"] - PEER_FRAME.x, c["y"] - PEER_FRAME.y) < 0.05


def test_peers_on_another_clock_are_put_on_ours_by_the_smallest_delivery_offset():
    now = [0.0]
    bus, peer, agent, room = _setup(clock=lambda: now[0])
    _meet(bus, peer, agent, clock_offset=5000.0, now=now)  # robot 1 booted 5000 s before robot 0
    frames = agent.stats_snapshot()["frames"]
    assert frames["dropped_unbracketed"] <= 1  # the first sighting, 10 ms before the first pose arrived
    assert frames["peers"]["1"]["estimate"] is not None


def test_without_a_clock_peer_stamps_from_another_clock_never_bracket_a_sighting():
    bus, peer, agent, room = _setup()
    _meet(bus, peer, agent, clock_offset=5000.0)
    frames = agent.stats_snapshot()["frames"]
    assert frames["peers"]["1"]["estimate"] is None


@pytest.mark.parametrize("frames", ["shared", "unknown"])
def test_sightings_are_counted_in_both_modes(frames):
    agent = SwarmAgent(0, AgentConfig(frames=frames), InProcessBus().endpoint(0))
    agent.add_sighting(Sighting(0.0, 1, 0.5, 0.1), Pose2(0.0, 0.0, 0.0))
    stats = agent.stats_snapshot()
    assert stats["sightings"] == 1
    assert ("frames" in stats) == (frames == "unknown")


@pytest.mark.parametrize("delay", [0.0, 0.2])
def test_a_node_takes_its_own_pose_at_the_sightings_stamp_not_when_it_is_handed_over(delay):
    """The robot turns in place at 90°/s; each camera frame reaches the node ``delay`` s after it was
    taken. At the frame's stamp the robot faced 18° elsewhere than when it is handed over: only the
    pose at the stamp (from the odometry) gives the peer's frame."""
    from common.types import Odometry
    from node.config import NodeConfig
    from node.swarm_node import SwarmNode

    bus = InProcessBus()
    config = NodeConfig.model_validate({"protocol": {"frames": "unknown"}, "swarm": {"pose_source": "odometry"}})
    node = SwarmNode(0, config, bus.endpoint(0), Pose2(0.0, 0.0, 0.0))
    peer, seq = bus.endpoint(1), 0
    turn = math.pi / 2
    for k in range(int(16.5 * 20) + 1):
        t = k / 20
        node.add_odometry(Odometry(t, Pose2(0.0, 0.0, turn * t)))
        if k % 10 == 0:
            seq += 1
            peer.publish_pose(_pose_message(t, seq), t)
            bus.deliver_due(t)
        if k % 5 == 0 and t - delay >= 0 and t <= 16.0:
            s = t - delay
            seen = PEER_FRAME.compose(_peer_path(s))
            bearing = math.atan2(seen.y, seen.x) - turn * s
            node.sight(Sighting(s, 1, math.hypot(seen.x, seen.y), math.remainder(bearing, 2 * math.pi)))
    confirmation = node.protocol_stats()["frame_confirmations"][-1]
    assert math.hypot(confirmation["x"] - PEER_FRAME.x, confirmation["y"] - PEER_FRAME.y) < 0.03
    assert abs(confirmation["theta"] - PEER_FRAME.theta) < math.radians(1.5)
