"""Hostile peers (issue 10, findings 1-6): every attack refused with its reason, within its bound.

Bounds: each hostile message refused in ≤ 50 ms (issue 10), and memory bounded
structurally (no canvas allocated, history and per-source state capped).
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
import tracemalloc
import zlib

import pytest
from pydantic import ValidationError

from common.settings import ConfigError, validate
from exchange import (
    AgentConfig,
    DecodeError,
    MapMessage,
    SwarmAgent,
    decode,
    encode,
    start_epoch,
)
from exchange.signing import swarm_signing
from hardware.robot_config import RobotConfig
from node.config import NodeConfig
from tests.hostile.peer_attacks import (
    GIB,
    PEER,
    RECEIVER,
    SWARM_IDS,
    Target,
    deflate_bomb,
    key_files,
    map_frame,
    png,
    png_chunk,
    room,
    signed_map,
    signed_pose,
    small_map,
    zip_bomb_map,
)

LIMIT_S = 0.050
LIMIT_BYTES = 20 * 2**20


def _timed(target: Target, data: bytes, kind: str = "map") -> tuple[str, float]:
    start = time.perf_counter()
    reason = target.feed(data, kind)
    return reason, time.perf_counter() - start


# --- 1. absurd but finite geometry ---------------------------------------------------
@pytest.mark.parametrize(
    "attack",
    [
        {"origin": (1e6, 0.0)},  # once 11 GB before failing
        {"origin": (1000.0, 1000.0)},  # once 14.5 s and 2 GB per merge
        {"origin": (300.0, 0.0)},  # once seconds and hundreds of MB, re-published to the swarm
        {"resolution": 1e308},  # once OverflowError
        {"resolution": 1e-3},  # once a canvas of 25 million cells per metre²
        {"origin": (150.0, 150.0)},  # inside the world, but a union canvas of 9 million cells
    ],
)
def test_absurd_geometry_is_refused_and_the_robot_keeps_its_maps(attack):
    target = Target()
    global_before = target.agent.global_map
    tracemalloc.start()
    reason, seconds = _timed(target, small_map(**attack))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert reason == "bad_geometry"
    assert seconds <= LIMIT_S and peak <= LIMIT_BYTES
    assert target.agent.received_map is None and target.agent.global_map is global_before
    target.agent.set_local_map(2.0, room())  # later local-map updates no longer fail
    assert target.agent.global_map.width == 100
    assert target.feed(small_map(origin=(0.5, 0.5), seq=1)) == "accepted"  # and the peer's sane map still gets in


def test_a_merge_that_fails_changes_nothing_and_is_counted():
    # limits lifted on purpose: the union canvas of ~4e14 cells cannot be allocated
    target = Target(AgentConfig(swarm_ids=SWARM_IDS, world_bound=1e8, max_canvas_cells=2**62))
    global_before = target.agent.global_map
    assert target.feed(small_map(origin=(1e6, 1e6))) == "merge_error"
    assert target.agent.received_map is None and target.agent.global_map is global_before
    assert target.agent.stats.per_source[PEER].ignored["merge_error"] == 1
    target.agent.set_local_map(2.0, room())
    assert target.feed(small_map(origin=(0.5, 0.5), seq=1)) == "accepted"


def test_maps_of_another_cell_size_than_the_robots_grid_are_refused():
    target = Target(resolution=0.1)  # a swarm on a 10 cm grid
    assert target.feed(small_map(resolution=0.05)) == "bad_geometry"
    assert target.feed(small_map(resolution=0.1, origin=(0.5, 0.5), seq=1)) == "accepted"


# --- 2. decompression bombs, and decoding outside the lock ---------------------------
def test_a_zip_bomb_is_refused_after_inflating_only_the_declared_size():
    bomb = zip_bomb_map(GIB)  # 1 MiB on the wire, 1 GiB inflated
    assert len(bomb) < 1.1 * 2**20
    target = Target()
    tracemalloc.start()
    reason, seconds = _timed(target, bomb)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert reason == "inflate_limit" and seconds <= LIMIT_S and peak <= LIMIT_BYTES


def test_compressed_ancillary_chunks_are_refused_unread():
    ztxt = png_chunk(b"zTXt", b"comment\x00\x00" + deflate_bomb(GIB))
    stream = zlib.compress(bytes(8))  # too little image data for 10x10
    target = Target()
    assert target.feed(map_frame(png(10, 10, stream, extra=ztxt), 10, 10)) == "bad_png_format"
    assert target.feed(map_frame(png(10, 10, stream), 10, 10, seq=1)) == "corrupt_png"


def test_maps_are_decoded_while_another_thread_holds_the_agent_lock():
    target = Target()
    data = signed_map(room(), None, seq=7)
    done = []
    with target.agent._lock:  # SLAM or driving holds the agent: decoding must not wait for it
        worker = threading.Thread(target=lambda: done.append(target.agent._decode(data, None, MapMessage)))
        worker.start()
        worker.join(timeout=2.0)
        assert done and done[0].seq == 7
    worker.join()


# --- 3. unknown ids and bounded history ----------------------------------------------
def test_forged_ids_create_no_state_and_the_history_is_bounded():
    target = Target(AgentConfig(swarm_ids=SWARM_IDS, history=100))
    agent = target.agent
    for source in range(1000, 21000):  # 20 000 forged ids
        target.peer.publish_map(small_map(source=source), 1.0)
    target.bus.deliver_due(1.0)
    assert agent.stats.ignored["unknown_id"] == 20000
    assert set(agent.stats.per_source) <= set(SWARM_IDS) and len(agent._tracker) <= 2 * len(SWARM_IDS)
    assert len(agent.stats.ignored_messages) == 100
    assert len(json.dumps(agent.stats_snapshot())) < 20_000
    for seq in range(150):  # 150 decisions from the real peer: counts grow, the list stays at 100
        target.feed(small_map(origin=(0.5, 0.5), seq=seq))
    stats = agent.stats
    assert stats.accepted + stats.rejected == 150 and len(stats.decisions) == 100
    assert stats.decisions[-1].stamp > stats.decisions[0].stamp  # the last 100 kept


def test_without_an_id_list_the_number_of_senders_is_capped():
    target = Target(AgentConfig(swarm_ids=None, max_sources=8))
    reasons = [target.feed(small_map(source=source)) for source in range(100, 120)]
    assert reasons.count("too_many_sources") >= 20 - 8
    assert len(target.agent.stats.per_source) <= 8 and len(target.agent._tracker) <= 9


# --- 4. no own pose -------------------------------------------------------------------
@pytest.mark.parametrize("own_pose", [None, (math.nan, 0.0, 0.0), (0.0, math.inf, 0.0)])
def test_a_robot_that_does_not_know_where_it_is_ignores_maps(own_pose):
    target = Target()
    if own_pose is None:
        target.agent._own_position = None  # never had a pose
    else:
        target.agent.set_pose(1.0, *own_pose)
    target.feed(signed_pose(None, x=700.0, seq=1), "pose")  # the peer is 700 m away
    reason, seconds = _timed(target, small_map(seq=1))
    assert reason == "no_own_pose" and seconds <= LIMIT_S
    assert target.agent.received_map is None
    target.agent.set_pose(2.0, 699.9, 0.0, 0.0)  # SLAM recovers, next to the peer
    assert target.feed(small_map(origin=(0.5, 0.5), seq=2)) in ("bad_geometry", "accepted")


# --- 5. replay lockout ------------------------------------------------------------------
def test_a_replayed_old_session_never_silences_the_live_one():
    key = "swarm key"
    target = Target(AgentConfig(swarm_ids=SWARM_IDS, key=key))
    old_epoch, live_epoch = 1_000, 2_000  # the sender's epoch grows across its restarts
    recording = signed_pose(key, epoch=old_epoch, seq=5)
    assert target.feed(signed_pose(key, epoch=live_epoch, seq=1), "pose") == "pose"
    reason, seconds = _timed(target, recording, "pose")
    assert reason == "stale_session" and seconds <= LIMIT_S
    live = [target.feed(signed_pose(key, epoch=live_epoch, seq=2 + k), "pose") for k in range(10)]
    assert live == ["pose"] * 10  # 10 of 10 live messages still heard


def test_a_recording_heard_first_cannot_retire_the_live_session():
    key = "swarm key"
    target = Target(AgentConfig(swarm_ids=SWARM_IDS, key=key))
    assert target.feed(signed_pose(key, epoch=1_000, seq=99), "pose") == "pose"  # before it heard the live robot
    assert target.feed(signed_pose(key, epoch=2_000, seq=0), "pose") == "pose"
    # more than 16 restarts later, every old session stays refused
    for epoch in range(3_000, 3_020):
        assert target.feed(signed_pose(key, epoch=epoch, seq=0), "pose") == "pose"
    assert target.feed(signed_pose(key, epoch=2_000, seq=1), "pose") == "stale_session"
    assert target.feed(signed_pose(key, epoch=1_000, seq=100), "pose") == "stale_session"


def test_a_forged_top_sequence_number_needs_the_key():
    key = "swarm key"
    target = Target(AgentConfig(swarm_ids=SWARM_IDS, key=key))
    forged = signed_pose("guessed", epoch=2**64 - 1, seq=2**64 - 1)
    assert target.feed(forged, "pose") == "bad_signature"
    assert target.feed(signed_pose(key, epoch=5, seq=0), "pose") == "pose"


def test_the_epoch_grows_across_restarts_even_when_the_clock_steps_back(tmp_path):
    state = tmp_path / "epoch"
    ahead = time.time_ns() // 1000 + 10**12  # a clock that was once far ahead, then corrected
    state.write_text(f"{ahead}\n")
    epochs = [start_epoch(state) for _ in range(20)]
    assert epochs == list(range(ahead + 1, ahead + 21))
    state.write_text("garbage")  # a damaged file: the clock still orders restarts
    assert start_epoch(state) >= time.time_ns() // 1000 - 10**6
    assert start_epoch() > epochs[0] - 10**12  # no file: the wall clock in µs


def test_an_epoch_that_cannot_be_kept_is_warned_about_and_the_robot_still_speaks(tmp_path, caplog):
    blocked = tmp_path / "a-file"
    blocked.write_text("not a directory")
    before = time.time_ns() // 1000
    with caplog.at_level("WARNING", logger="exchange.freshness"):
        epoch = start_epoch(blocked / "epoch")  # its folder cannot exist: a full or read-only disk behaves alike
    assert epoch >= before and "restarts are ordered by the clock alone" in caplog.text


def test_an_agent_restart_persists_its_epoch(tmp_path):
    config = AgentConfig(epoch_file=str(tmp_path / "epoch"))
    bus = Target().bus
    first = SwarmAgent(7, config, bus.endpoint(7))._session
    first_restart = SwarmAgent(8, config, bus.endpoint(8))._session
    assert first_restart > first and int((tmp_path / "epoch").read_text()) == first_restart


# --- 6. identity -----------------------------------------------------------------------
def test_the_key_expressions_robot_id_must_be_the_headers():
    target = Target()
    before = target.agent.stats_snapshot()
    target.agent._on_map_bytes(small_map(source=3), sender=str(PEER))  # robot 2's key, robot 3's header
    assert target.agent.stats.decode_errors["source_mismatch"] == 1
    assert target.agent.stats.received == before["received"]
    target.agent._on_map_bytes(small_map(source=PEER, origin=(0.5, 0.5)), sender=str(PEER))
    assert target.agent.stats.accepted == 1


def test_a_mismatched_key_expression_is_refused_over_zenoh():
    zenoh_transport = pytest.importorskip("exchange.zenoh_transport")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    common = {"multicast_scouting": False, "config_overrides": {"scouting/gossip/enabled": False}}
    receiver_link = zenoh_transport.ZenohTransport(RECEIVER, listen=[f"tcp/127.0.0.1:{port}"], **common)
    receiver = SwarmAgent(RECEIVER, AgentConfig(swarm_ids=SWARM_IDS), receiver_link)
    rogue = zenoh_transport.ZenohTransport(PEER, endpoints=[f"tcp/127.0.0.1:{port}"], listen=[], **common)
    try:
        deadline = time.monotonic() + 10
        while not receiver.stats.decode_errors and time.monotonic() < deadline:
            rogue.publish_map(small_map(source=3), 0.0)  # on graphslam/swarm/2/map, claiming to be robot 3
            time.sleep(0.1)
        assert set(receiver.stats.decode_errors) == {"source_mismatch"}
    finally:
        receiver.close()
        rogue.close()


def test_an_empty_key_is_a_one_line_config_error():
    with pytest.raises(ValidationError):
        AgentConfig(key="")
    with pytest.raises(ConfigError) as info:
        validate(NodeConfig, {"protocol": {"key": ""}}, "robot.yaml")
    message = str(info.value)
    assert "\n" not in message and message.startswith("robot.yaml: protocol.key: an empty key")


def _ed25519(files, public, robot):
    return AgentConfig(swarm_ids=SWARM_IDS, signing_key_file=str(files[robot]), public_keys=public)


def test_one_robots_key_cannot_impersonate_another(tmp_path):
    files, public = key_files(tmp_path, SWARM_IDS)
    signing = {r: swarm_signing(None, str(files[r]), public) for r in (2, 3)}
    target = Target(_ed25519(files, public, RECEIVER), peer_key=signing[2])
    stolen = encode(MapMessage(PEER, 1, 1.0, room(), session=1), signing[3])  # robot 3's key, robot 2's id
    reason, seconds = _timed(target, stolen)
    assert reason == "bad_signature" and seconds <= LIMIT_S
    assert target.feed(encode(MapMessage(PEER, 2, 1.0, room(), session=1), signing[2])) == "accepted"
    hmac_signed = signed_map(room(), "a shared key", seq=3)
    assert target.feed(hmac_signed) == "wrong_scheme"
    assert target.feed(small_map(seq=4)) == "unsigned"


def test_a_signature_from_a_robot_without_a_listed_key_is_refused(tmp_path):
    files, public = key_files(tmp_path, [1, 2, 3, 4])
    listed = {r: public[r] for r in SWARM_IDS}
    receiver = Target(AgentConfig(signing_key_file=str(files[1]), public_keys=listed))
    outsider = SwarmAgent(4, AgentConfig(signing_key_file=str(files[4]), public_keys=public), receiver.bus.endpoint(4))
    data = encode(MapMessage(4, 0, 1.0, room(), session=1), outsider._signing)
    with pytest.raises(DecodeError) as info:
        decode(data, key=receiver.agent._signing)
    assert info.value.reason == "unknown_key"


def test_ed25519_configuration_errors_are_one_line(tmp_path):
    files, public = key_files(tmp_path, SWARM_IDS)
    with pytest.raises(ValueError, match="is not the key protocol.public_keys lists for robot 2"):
        SwarmAgent(2, _ed25519(files, public, 3), Target().bus.endpoint(9))
    robot_file = {"robot": {"id": 2}, "protocol": {"swarm_ids": SWARM_IDS, "signing_key_file": str(files[3])}}
    robot_file["protocol"]["public_keys"] = public
    with pytest.raises(ConfigError, match="^rvr2.yaml: protocol.signing_key_file is not the key"):
        validate(RobotConfig, robot_file, "rvr2.yaml")  # refused when the file is read, before anything starts
    for protocol, words in (
        ({"signing_key_file": str(files[1])}, "needs both"),
        ({"signing_key_file": str(files[1]), "public_keys": public, "key": "k"}, "exclude each other"),
        ({"signing_key_file": str(tmp_path / "missing.pem"), "public_keys": public}, "cannot read"),
        ({"signing_key_file": str(files[1]), "public_keys": {1: "not base64!"}}, r"public_keys\[1\]: not the base64"),
    ):
        with pytest.raises(ConfigError, match=words) as info:
            validate(NodeConfig, {"protocol": protocol})
        assert "\n" not in str(info.value)


def test_every_hostile_benchmark_case_is_refused():
    from benchmarks.hostile_peers import cases

    outcomes = {name: run() for name, run in cases()}
    assert outcomes.pop("largest map the limits accept") == "accepted"  # the one case meant to get in
    refused = [o for o in outcomes.values() if o not in ("accepted", "rejected", "pose", "nothing")]
    assert len(refused) == len(outcomes), outcomes
