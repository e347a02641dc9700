"""Hostile peers for benchmarks/bench_hostile.py: the worst message of each class (issue 10, findings 1-6).

Each ``run()`` feeds its message to a real ``SwarmAgent`` on an ``InProcessBus``
(tests/hostile/peer_attacks.py's ``Target``) and returns what the agent did:
the refusal reason. The last case is not refused: the largest map the default
limits let in, merged, for the cost of the worst accepted message.

    python benchmarks/bench_hostile.py --only hostile_peers
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository, for tests.hostile

from exchange import AgentConfig, MapMessage, encode
from exchange.signing import swarm_signing
from occupancy import FREE, MapImage
from tests.hostile import peer_attacks as attack

KEY = "swarm key"


def _feed(data: bytes, kind: str = "map", target: attack.Target | None = None, **config):
    target = target or attack.Target(AgentConfig(**{"swarm_ids": attack.SWARM_IDS, **config}))
    return lambda: target.feed(data, kind)


def _forged_ids(count: int = 1000):
    target = attack.Target()
    messages = [attack.small_map(source=1000 + k) for k in range(count)]

    def run() -> str:
        for m in messages:
            target.peer.publish_map(m, 1.0)
        target.bus.deliver_due(1.0)
        stats = target.agent.stats
        return f"unknown_id x{stats.ignored['unknown_id']}, {len(stats.per_source)} source(s) kept"

    return run


def _no_own_pose():
    target = attack.Target()
    target.agent.set_pose(1.0, math.nan, 0.0, 0.0)
    target.feed(attack.signed_pose(None, x=700.0, seq=1), "pose")
    return _feed(attack.small_map(seq=1), target=target)


def _replay_after_live():
    target = attack.Target(AgentConfig(swarm_ids=attack.SWARM_IDS, key=KEY))
    target.feed(attack.signed_pose(KEY, epoch=2_000, seq=1), "pose")  # the live session
    recording = attack.signed_map(attack.room(), KEY, epoch=1_000, seq=50)  # of an earlier session
    return _feed(recording, target=target)


def _source_mismatch():
    target = attack.Target()
    data = attack.small_map(source=3)
    return lambda: _mismatch(target, data)


def _mismatch(target: attack.Target, data: bytes) -> str:
    target.agent._on_map_bytes(data, sender=str(attack.PEER))  # as Zenoh delivers it: robot 2's key, robot 3's header
    return next(iter(target.agent.stats.decode_errors))


def _impersonation():
    files, public = attack.key_files(Path(tempfile.mkdtemp(prefix="hostile-peers-")), attack.SWARM_IDS)
    receiver = AgentConfig(swarm_ids=attack.SWARM_IDS, signing_key_file=str(files[1]), public_keys=public)
    target = attack.Target(receiver, peer_key=swarm_signing(None, str(files[attack.PEER]), public))
    stolen = swarm_signing(None, str(files[3]), public)  # robot 3's key, signing as robot 2
    return _feed(encode(MapMessage(attack.PEER, 1, 1.0, attack.room(), session=1), stolen), target=target)


def _largest_accepted():
    side = math.isqrt(AgentConfig().max_canvas_cells) - 1
    image = MapImage(np.full((side, side), FREE, np.uint8), 0.05, -2.5, -2.5)
    return _feed(attack.signed_map(image, None, seq=1))


def cases() -> list[tuple[str, object]]:
    ztxt = attack.png_chunk(b"zTXt", b"comment\x00\x00" + attack.deflate_bomb(attack.GIB))
    return [
        ("geometry: origin 1e6 m", _feed(attack.small_map(origin=(1e6, 0.0)))),
        ("geometry: origin 1000 m", _feed(attack.small_map(origin=(1000.0, 1000.0)))),
        ("geometry: resolution 1e308 m", _feed(attack.small_map(resolution=1e308))),
        ("geometry: resolution 1e-3 m", _feed(attack.small_map(resolution=1e-3))),
        ("geometry: canvas 9e6 cells", _feed(attack.small_map(origin=(150.0, 150.0)))),
        ("zip bomb: 1 GiB in IDAT", _feed(attack.zip_bomb_map(attack.GIB))),
        ("zip bomb: 1 GiB in zTXt", _feed(attack.map_frame(attack.png(10, 10, b"", extra=ztxt), 10, 10))),
        ("forged ids: 1000 unknown", _forged_ids()),
        ("too many sources", _feed(attack.small_map(source=99), swarm_ids=None, max_sources=1)),
        ("own pose NaN, peer 700 m", _no_own_pose()),
        ("replay of an old session", _replay_after_live()),
        ("forged seq 2^64-1 (HMAC)", _feed(attack.signed_pose("guess", epoch=2**64 - 1, seq=2**64 - 1), "pose", key=KEY)),
        ("key expression != header", _source_mismatch()),
        ("Ed25519: robot 3 signs as 2", _impersonation()),
        ("largest map the limits accept", _largest_accepted()),
    ]
