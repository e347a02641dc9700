"""The swarm agent: receive rules, the thesis' experiment-2 decisions, relaying, statistics."""

import json
import math

import numpy as np
import pytest
from pydantic import ValidationError

from exchange import AgentConfig, InProcessBus, MapMessage, PoseMessage, SwarmAgent, encode, merge, rmsd
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage

SIDE = 100  # 100 x 100 = 10 000 cells: an RMSD of c/100 grey levels is a squared-difference sum of c**2


def _room(seed=0):
    rng = np.random.default_rng(seed)
    pixels = np.full((SIDE, SIDE), UNKNOWN, np.uint8)
    pixels[10:90, 10:90] = FREE
    pixels[10, 10:90] = pixels[89, 10:90] = OCCUPIED
    pixels[rng.integers(10, 90, 30), rng.integers(10, 90, 30)] = OCCUPIED
    return MapImage(pixels, 0.05, -2.5, -2.5)


def _image_with_rmsd(reference: MapImage, value: float) -> MapImage:
    """A map on ``reference``'s grid whose RMSD against it is exactly ``value`` (two decimals).

    The squared differences must sum to ``(100 * value)**2``; write that integer as a
    sum of squares greedily (steps of at most 100 grey levels, one cell each).
    """
    assert reference.pixels.size == SIDE * SIDE
    remaining = round(value * 100) ** 2
    pixels = reference.pixels.copy()
    flat = pixels.reshape(-1)
    cell = 0
    while remaining:
        step = min(100, math.isqrt(remaining))
        level = int(flat[cell])
        flat[cell] = level + step if level + step <= 255 else level - step
        remaining -= step * step
        cell += 1
    image = MapImage(pixels, reference.resolution, reference.origin_x, reference.origin_y)
    assert rmsd(image, reference) == pytest.approx(value, abs=1e-12)
    return image


class _Peer:
    """A robot that sends exactly the map it is given (no protocol state of its own)."""

    def __init__(self, bus, robot_id, key=None, swarm="swarm"):
        self.transport = bus.endpoint(robot_id)
        self.robot_id, self.key, self.swarm = robot_id, key, swarm
        self.seq = 0

    def _next(self):
        self.seq += 1
        return self.seq

    def pose(self, stamp, x, y):
        message = PoseMessage(self.robot_id, self._next(), stamp, x, y, 0.0, self.swarm, session=1)
        self.transport.publish_pose(encode(message, self.key), stamp)

    def send(self, stamp, image, source_id=None):
        message = MapMessage(source_id if source_id is not None else self.robot_id, self._next(), stamp, image, self.swarm, 1)
        data = encode(message, self.key)
        self.transport.publish_map(data, stamp)
        return data


def _swarm(config=None, robot_id=0, peers=(2, 3), **bus_args):
    bus = InProcessBus(**bus_args)
    agent = SwarmAgent(robot_id, config or AgentConfig(swarm_ids=[0, 1, 2, 3]), bus.endpoint(robot_id))
    agent.set_pose(0.0, 0.0, 0.0, 0.0)
    peers = {i: _Peer(bus, i, key=agent.config.key) for i in peers}
    for i, peer in peers.items():
        peer.pose(0.0, 0.3 * i, 0.0)
    bus.deliver_due(0.0)
    return bus, agent, peers


# --- the thesis' decisions ---------------------------------------------------------
#: Thesis ch. 5, experiment 2, robot rvr0: the first map (from rvr2, no RMSD: it is
#: accepted unconditionally), then six more with these RMSDs against the gate reference.
EXPERIMENT_2 = [(2, None), (2, 6.67), (3, 8.33), (2, 7.54), (2, 5.00), (3, 8.74), (2, 7.37)]


@pytest.mark.parametrize("gate_reference", ["received", "last_accepted"])
@pytest.mark.parametrize(
    ("threshold", "expected"),
    [
        # threshold 8: 8.33 and 8.74 pass -> 2 gated acceptances, 3 accepted in total with the first
        (8.0, [True, False, True, False, False, True, False]),
        # threshold 4: all six pass -> 6 gated acceptances, 7 in total ("rvr0 accepted 7 map messages")
        (4.0, [True] * 7),
    ],
)
def test_thesis_experiment_2_decisions(threshold, expected, gate_reference):
    config = AgentConfig(threshold=threshold, gate_reference=gate_reference, swarm_ids=[0, 2, 3])
    bus, agent, peers = _swarm(config)
    agent.set_local_map(0.0, _room(seed=9))
    for k, (source, value) in enumerate(EXPERIMENT_2, start=1):
        if value is None:
            image = _room()
        else:
            reference = agent.received_map if gate_reference == "received" else agent.last_accepted
            image = _image_with_rmsd(reference, value)
        peers[source].send(float(k), image)
        bus.deliver_due(float(k))

    decisions = agent.stats.decisions
    assert [d.accepted for d in decisions] == expected
    assert [d.source for d in decisions] == [s for s, _ in EXPERIMENT_2]
    assert decisions[0].rmsd is None and decisions[0].reason == "first_message"
    for decision, (_, value) in zip(decisions[1:], EXPERIMENT_2[1:]):
        assert decision.rmsd == pytest.approx(value, abs=1e-9)
    gated_accepts = sum(expected[1:])
    assert agent.stats.accepted == 1 + gated_accepts
    assert agent.stats.rejected == len(EXPERIMENT_2) - 1 - gated_accepts
    assert agent.stats.first_accepted_stamp == 1.0
    per_source = agent.stats.per_source
    assert per_source[3].accepted == sum(e for e, (s, _) in zip(expected, EXPERIMENT_2) if s == 3)


def test_first_acceptance_sets_r_and_a_and_merges_g():
    bus, agent, peers = _swarm()
    local, incoming = _room(seed=1), _room(seed=2)
    agent.set_local_map(0.0, local)
    assert agent.global_map is local and agent.received_map is None and agent.last_accepted is None
    peers[2].send(1.0, incoming)
    bus.deliver_due(1.0)
    np.testing.assert_array_equal(agent.received_map.pixels, incoming.pixels)
    assert agent.last_accepted is agent.received_map
    np.testing.assert_array_equal(agent.global_map.pixels, merge(incoming, local).pixels)


def test_second_acceptance_merges_into_r_and_replaces_a():
    bus, agent, peers = _swarm(AgentConfig(threshold=0.0))
    first, second = _room(seed=1), _room(seed=2)
    peers[2].send(1.0, first)
    peers[3].send(2.0, second)
    bus.deliver_due(2.0)
    np.testing.assert_array_equal(agent.received_map.pixels, merge(first, second).pixels)
    np.testing.assert_array_equal(agent.last_accepted.pixels, second.pixels)


def test_global_map_is_rebuilt_when_the_local_map_changes():
    bus, agent, peers = _swarm()
    peers[2].send(1.0, _room(seed=1))
    bus.deliver_due(1.0)
    new_local = _room(seed=5)
    agent.set_local_map(2.0, new_local)
    np.testing.assert_array_equal(agent.global_map.pixels, merge(agent.received_map, new_local).pixels)


def test_agent_without_local_map_relays_what_it_received():
    bus = InProcessBus()
    config = AgentConfig(swarm_ids=[1, 2, 3])
    relay = SwarmAgent(1, config, bus.endpoint(1))
    listener = SwarmAgent(3, config, bus.endpoint(3))
    source = _Peer(bus, 2)
    relay.set_local_map(0.0, None)  # SLAM down (thesis, experiment 3)
    assert relay.perceive(0.0) is False  # nothing to send yet
    relay.set_pose(0.0, 0.0, 0.0, 0.0)
    listener.set_pose(0.0, 0.5, 0.0, 0.0)
    source.pose(0.0, -0.5, 0.0)
    bus.deliver_due(0.0)

    image = _room(seed=3)
    source.send(1.0, image)
    bus.deliver_due(1.0)  # the listener hears robot 2 too, but it is 1 m away: exactly max_distance, considered
    assert relay.global_map is relay.received_map
    assert relay.perceive(2.0) is True
    bus.deliver_due(2.0)
    assert listener.stats.per_source[1].accepted == 0  # its first message came from robot 2 ...
    assert listener.stats.per_source[1].rejected == 1  # ... and the relayed copy is identical (RMSD 0)
    assert listener.stats.decisions[-1].rmsd == 0.0
    assert relay.stats.maps_sent == 1


def test_relayed_map_is_accepted_by_a_robot_that_did_not_hear_the_source():
    bus = InProcessBus()
    relay = SwarmAgent(1, AgentConfig(swarm_ids=[1, 2, 3]), bus.endpoint(1))
    listener = SwarmAgent(3, AgentConfig(swarm_ids=[1, 3]), bus.endpoint(3))  # robot 2 unknown to it
    source = _Peer(bus, 2)
    relay.set_local_map(0.0, None)
    relay.set_pose(0.0, 0.0, 0.0, 0.0)
    listener.set_pose(0.0, 0.5, 0.0, 0.0)
    source.pose(0.0, -0.5, 0.0)
    image = _room(seed=3)
    source.send(1.0, image)
    bus.deliver_due(1.0)
    relay.perceive(2.0)
    bus.deliver_due(2.0)
    assert listener.stats.ignored["unknown_id"] == 1
    assert listener.stats.per_source[1].accepted == 1
    np.testing.assert_array_equal(listener.received_map.pixels, image.pixels)


# --- ignored messages ---------------------------------------------------------------
def test_own_unknown_far_and_poseless_messages_are_ignored_with_their_reason():
    bus, agent, peers = _swarm(AgentConfig(swarm_ids=[0, 2, 3, 4]), peers=(2, 3, 7))
    peers[4] = _Peer(bus, 4)
    peers[3].pose(0.5, 1.5, 0.0)  # robot 3 moves 1.5 m away
    peers[4].transport.publish_pose(b"", 0.5)  # robot 4's pose never arrives intact
    bus.deliver_due(0.5)
    image = _room()
    peers[2].send(1.0, image, source_id=0)  # claims to be the agent itself
    peers[7].send(1.0, image)  # not in the swarm's id list
    peers[3].send(1.0, image)  # too far
    peers[4].send(1.0, image)  # no pose known
    bus.deliver_due(1.0)
    stats = agent.stats
    assert dict(stats.ignored) == {"own_id": 1, "unknown_id": 1, "too_far": 1, "no_pose": 1}
    assert stats.considered == 0 and stats.decisions == []
    assert stats.per_source[3].received == 1 and stats.per_source[3].ignored["too_far"] == 1
    assert sorted((i.source, i.reason, i.stamp) for i in stats.ignored_messages) == [
        (0, "own_id", 1.0), (3, "too_far", 1.0), (4, "no_pose", 1.0), (7, "unknown_id", 1.0)
    ]  # each with the stamp and source it came with, for the exchange timeline
    assert stats.decode_errors["truncated"] == 1
    # the same map from a robot in range is then the first accepted one
    peers[2].send(2.0, image)
    bus.deliver_due(2.0)
    assert stats.accepted == 1 and stats.decisions[0].reason == "first_message"


def test_any_id_is_accepted_without_an_id_list():
    bus, agent, peers = _swarm(AgentConfig(swarm_ids=None), peers=(42,))
    peers[42].pose(0.0, 0.2, 0.0)
    bus.deliver_due(0.0)
    peers[42].send(1.0, _room())
    bus.deliver_due(1.0)
    assert agent.stats.per_source[42].accepted == 1


def test_undecodable_forged_and_replayed_messages_are_refused_and_counted():
    config = AgentConfig(key="swarm key")
    bus, agent, peers = _swarm(config)
    forger = _Peer(bus, 9, key="guessed key")
    peers[2].transport.publish_map(b"garbage, not a message", 1.0)
    forger.send(1.0, _room(), source_id=3)
    genuine = peers[2].send(1.0, _room())
    peers[2].transport.publish_map(genuine, 1.0)  # replay of the same bytes
    bus.deliver_due(1.0)
    stats = agent.stats
    assert dict(stats.decode_errors) == {"bad_magic": 1, "bad_signature": 1, "replayed": 1}
    assert stats.ignored["decode_error"] == 3
    assert stats.received == 1 and stats.accepted == 1


# --- configuration and statistics ---------------------------------------------------
def test_config_defaults_are_the_thesis_values_and_typos_are_refused():
    config = AgentConfig()
    assert (config.threshold, config.max_distance, config.map_update_interval) == (8.0, 1.0, 2.0)
    assert config.gate_reference == "received" and config.swarm_ids is None and config.key is None
    with pytest.raises(ValidationError):
        AgentConfig(treshold=4.0)
    with pytest.raises(ValidationError):
        AgentConfig(swarm_id="a/b")
    with pytest.raises(ValidationError):
        AgentConfig(gate_reference="first")


def test_local_map_is_due_every_update_interval():
    bus = InProcessBus()
    agent = SwarmAgent(0, AgentConfig(map_update_interval=2.0), bus.endpoint(0))
    assert agent.local_map_due(0.0)
    agent.set_local_map(0.0, _room())
    assert not agent.local_map_due(1.9)
    assert agent.local_map_due(2.0)


def test_stats_are_json_serialisable():
    bus, agent, peers = _swarm(AgentConfig(threshold=0.0))
    peers[2].send(1.0, _room(seed=1))
    peers[3].send(1.5, _room(seed=2))
    bus.deliver_due(2.0)
    summary = json.loads(json.dumps(agent.stats.to_dict()))
    assert summary["accepted"] == 2
    assert summary["per_source"]["3"]["accepted"] == 1
    assert summary["decisions"][0] == {"stamp": 1.0, "source": 2, "rmsd": None, "accepted": True, "reason": "first_message"}
    assert summary["first_accepted_stamp"] == 1.0


def test_close_closes_the_transport():
    bus = InProcessBus()
    agent = SwarmAgent(0, AgentConfig(), bus.endpoint(0))
    other = bus.endpoint(1)
    inbox = []
    other.subscribe(inbox.append, inbox.append)
    agent.close()
    agent.set_pose(1.0, 0.0, 0.0, 0.0)
    bus.deliver_due(1.0)
    assert inbox == []
