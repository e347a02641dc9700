"""Hostile peers, built on demand for tests/hostile/test_hostile_peers.py and benchmarks/hostile_peers.py.

Each builder returns the bytes one attacker of issue 10 (findings 1-6) puts on
the wire; :class:`Target` is a real ``SwarmAgent`` on an ``InProcessBus`` that
knows where it and its peer are and holds a local map, so that every message
it receives reaches the rule that must refuse it; ``Target.feed`` returns why.
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import numpy as np
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from exchange import AgentConfig, InProcessBus, MapMessage, PoseMessage, SwarmAgent, codec, encode, public_key_text
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage

RECEIVER, PEER, SWARM_IDS = 1, 2, [1, 2, 3]
GIB = 1 << 30


def room(side: int = 100, origin: float = -2.5, resolution: float = 0.05) -> MapImage:
    """A 5 m × 5 m map at 5 cm (by default), walls around a free square: a typical local map."""
    pixels = np.full((side, side), UNKNOWN, np.uint8)
    pixels[10:-10, 10:-10] = FREE
    pixels[10, 10:-10] = pixels[-11, 10:-10] = OCCUPIED
    return MapImage(pixels, resolution, origin, origin)


class Target:
    """Robot 1 at the origin with a local map, hearing robot 2 at 0.2 m; ``feed`` delivers bytes from 2."""

    def __init__(self, config: AgentConfig | None = None, resolution: float = 0.05, peer_key=None) -> None:
        self.bus = InProcessBus()
        config = config or AgentConfig(swarm_ids=SWARM_IDS)
        self.agent = SwarmAgent(RECEIVER, config, self.bus.endpoint(RECEIVER), grid_resolution=resolution)
        self.peer = self.bus.endpoint(PEER)
        self.agent.set_pose(0.0, 0.0, 0.0, 0.0)
        self.agent.set_local_map(0.0, room(resolution=resolution))
        self.stamp = 0.0
        peer_key = config.key if peer_key is None else peer_key  # how the peer signs its pose
        self.feed(encode(PoseMessage(PEER, 0, 0.0, 0.2, 0.0, 0.0, session=1), peer_key), "pose")

    def feed(self, data: bytes, kind: str = "map") -> str:
        """Deliver one message; the reason it was refused, or ``accepted`` / ``rejected`` / ``pose``."""
        before = self.agent.stats_snapshot()
        self.stamp += 1.0
        (self.peer.publish_map if kind == "map" else self.peer.publish_pose)(data, self.stamp)
        self.bus.deliver_due(self.stamp)
        return outcome(before, self.agent.stats_snapshot())


def outcome(before: dict, after: dict) -> str:
    """What one message did, from two ``stats_snapshot()``s: its refusal reason or its decision."""
    for counts in ("decode_errors", "ignored"):
        grown = [k for k, n in after[counts].items() if n > before[counts].get(k, 0) and k != "decode_error"]
        if grown:
            return grown[0]
    if after["accepted"] > before["accepted"]:
        return "accepted"
    if after["rejected"] > before["rejected"]:
        return "rejected"
    return "pose" if after["poses_received"] > before["poses_received"] else "nothing"


def png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack("!I", len(body)) + kind + body + struct.pack("!I", zlib.crc32(kind + body))


def png(width: int, height: int, stream: bytes, extra: bytes = b"") -> bytes:
    """An 8-bit grey PNG with the given IDAT zlib stream (and ``extra`` chunks before it)."""
    ihdr = struct.pack("!IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + extra + png_chunk(b"IDAT", stream) + png_chunk(b"IEND", b"")


def map_frame(
    payload: bytes,
    width: int,
    height: int,
    resolution: float = 0.05,
    origin: tuple[float, float] = (0.0, 0.0),
    source: int = PEER,
    epoch: int = 1,
    seq: int = 0,
) -> bytes:
    """An unsigned map message around any payload, with whatever geometry the header claims; sent at 1 + seq."""
    swarm = b"swarm"
    return b"".join(
        [
            codec._PREFIX.pack(codec.MAGIC, codec.VERSION, codec.KIND_MAP, 0, len(swarm)),
            swarm,
            codec._COMMON.pack(source, epoch, seq, 1.0 + seq),
            codec._MAP.pack(resolution, *origin, width, height, codec.ENCODING_PNG, len(payload)),
            payload,
        ]
    )


def small_map(resolution: float = 0.05, origin: tuple[float, float] = (0.0, 0.0), **header) -> bytes:
    """A genuine 10×10 map message placed where the attacker says."""
    _, data = codec.cv2.imencode(".png", np.full((10, 10), FREE, np.uint8))
    return map_frame(data.tobytes(), 10, 10, resolution, origin, **header)


class _Bits:
    """A deflate bit writer: fields least significant bit first, Huffman codes most significant first."""

    def __init__(self) -> None:
        self.out, self._acc, self._n = bytearray(), 0, 0

    def put(self, value: int, count: int) -> None:
        self._acc |= value << self._n
        self._n += count
        while self._n >= 8:
            self.out.append(self._acc & 0xFF)
            self._acc >>= 8
            self._n -= 8

    def code(self, bits: str) -> None:
        for bit in bits:
            self.put(int(bit), 1)

    @property
    def aligned(self) -> bool:
        return self._n == 0

    def flush(self) -> bytes:
        if self._n:
            self.put(0, 8 - self._n)
        return bytes(self.out)


def deflate_bomb(size: int) -> bytes:
    """A zlib stream that inflates to at least ``size`` zero bytes, about ``size / 1032`` bytes long.

    One dynamic Huffman block in which "length 258, distance 1" costs two zero
    bits, so its body is nothing but zero bytes (built instantly, unlike
    compressing a gigabyte). Codes: lit/len 285 → 0, 0 → 10, 256 → 11; distance 0 → 0.
    """
    bits = _Bits()
    bits.put(1, 1)  # BFINAL
    bits.put(2, 2)  # dynamic Huffman
    bits.put(29, 5)  # HLIT: 286 lit/len codes
    bits.put(0, 5)  # HDIST: 1 distance code
    bits.put(15, 4)  # HCLEN: all 19 code-length codes (an even bit count, so the pairs below can align)
    for symbol in (16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15):
        bits.put({18: 1, 2: 2, 1: 2}.get(symbol, 0), 3)  # code-length codes: 18 → 0, 1 → 10, 2 → 11
    for symbol, extra in (("11", None), ("0", 127), ("0", 106), ("11", None), ("0", 17), ("10", None), ("10", None)):
        bits.code(symbol)  # lengths: 0 → 2, 255 zeros, 256 → 2, 28 zeros, 285 → 1; distance 0 → 1
        if extra is not None:
            bits.put(extra, 7)
    bits.code("10")  # the literal 0
    pairs = 0
    while not bits.aligned:
        bits.code("00")
        pairs += 1
    body = max(0, math.ceil((size - 1 - 258 * pairs) / (4 * 258)))
    tail = _Bits()
    tail.code("11")  # end of block
    total = 1 + 258 * (pairs + 4 * body)
    adler = ((total % 65521) << 16) | 1  # Adler-32 of ``total`` zero bytes
    return b"\x78\x01" + bits.flush() + bytes(body) + tail.flush() + struct.pack("!I", adler)


def zip_bomb_map(size: int = GIB) -> bytes:
    """A 10×10 map whose image data inflates to ``size`` bytes (the issue's 3.6 s of CPU)."""
    return map_frame(png(10, 10, deflate_bomb(size)), 10, 10)


def signed_map(image: MapImage, key, source: int = PEER, epoch: int = 1, seq: int = 0) -> bytes:
    return encode(MapMessage(source, seq, 1.0, image, session=epoch), key)


def signed_pose(key, source: int = PEER, epoch: int = 1, seq: int = 0, x: float = 0.2) -> bytes:
    return encode(PoseMessage(source, seq, 1.0, x, 0.0, 0.0, session=epoch), key)


def key_files(folder: Path, ids: list[int]) -> tuple[dict[int, Path], dict[int, str]]:
    """One PEM Ed25519 private key file per robot, and the ``public_keys`` section listing them all."""
    files, public = {}, {}
    for robot in ids:
        key = Ed25519PrivateKey.generate()
        files[robot] = folder / f"rvr{robot}.pem"
        pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
        files[robot].write_bytes(pem)
        public[robot] = public_key_text(key)
    return files, public
