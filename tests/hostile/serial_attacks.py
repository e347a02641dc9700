"""Hostile serial streams, built on demand for tests/hostile/test_hostile_serial.py and benchmarks/hostile_serial.py.

Each builder returns the bytes a broken or hostile device puts on the UART
(issue 10, finding 10). ``X4_SECOND`` and ``RVR_SECOND`` are one second of
each link at its baud rate (8N1: ten bits a byte), the unit the benchmark
measures in; ``feed`` hands a stream to a parser the way the drivers do, in reads.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from hardware.byte_stream import ByteStreamParser
from hardware.rvr import MAX_FRAME_BYTES, SOP, RvrPacket, RvrPacketParser
from hardware.ydlidar import (
    RevolutionAssembler,
    ScanPacketParser,
    X4Config,
    encode_scan_packet,
)

X4_SECOND = 128000 // 10
RVR_SECOND = 115200 // 10
X4_SAMPLES = 40  # a typical X4 packet


def x4_packet(k: int, start: bool = False, samples: int = X4_SAMPLES) -> bytes:
    first = (k * 7.0) % 360.0
    return encode_scan_packet(start, first, first + 5.0, np.full(samples, 1000.0 + k % 100), 7.0 if start else 0.0)


def x4_lost_start(size: int) -> bytes:
    """One start packet, then only ordinary packets: a revolution that never ends."""
    stream = bytearray(x4_packet(0, start=True))
    k = 1
    while len(stream) < size:
        stream += x4_packet(k)
        k += 1
    return bytes(stream)


def x4_false_headers(size: int) -> bytes:
    """Sync words whose headers announce the longest packet, each a bad checksum away from valid."""
    bad = bytearray(x4_packet(1, samples=255))
    bad[8] ^= 0xFF  # the CS word
    return bytes(bad) * (size // len(bad) + 1)


def x4_sync_flood(size: int) -> bytes:
    """Nothing but sync words: every one a malformed header."""
    return b"\xaa\x55" * (size // 2)


def rvr_frame(k: int, payload_bytes: int = 8) -> bytes:
    """A valid streaming notification; payloads of 0x8D make every byte escaped (two on the wire)."""
    return RvrPacket(0x18, 0x3D, k & 0xFF, bytes([SOP]) * payload_bytes, 0x08, None, 0x12).encode()


def rvr_long_frames(size: int) -> bytes:
    """Checksum-valid frames just over ``MAX_FRAME_BYTES`` escaped, between short valid ones."""
    long = rvr_frame(0, MAX_FRAME_BYTES // 2)  # 2 bytes a payload byte, plus the header: over the cap
    stream = bytearray()
    k = 0
    while len(stream) < size:
        stream += long + rvr_frame(k)
        k += 1
    return bytes(stream)


def rvr_unterminated(size: int) -> bytes:
    """One SOP and then no EOP, ever."""
    return bytes([SOP]) + bytes(range(0x10, 0x80)) * (size // 112 + 1)


def rvr_sop_flood(size: int) -> bytes:
    """Nothing but SOPs: every one cuts the frame before it short."""
    return bytes([SOP]) * size


def feed(parser: ByteStreamParser, stream: bytes, reads: Iterable[int]) -> tuple[list, int]:
    """``(packets, most bytes pending after any read)`` of feeding ``stream`` in reads of the given sizes."""
    out, pending, at = [], 0, 0
    for size in reads:
        if at >= len(stream):
            break
        out += parser.feed(stream[at : at + size])
        at += size
        pending = max(pending, parser.pending)
    if at < len(stream):
        out += parser.feed(stream[at:])
        pending = max(pending, parser.pending)
    return out, pending


def counts(parser: ByteStreamParser) -> tuple[int, int, int, int, int]:
    return parser.packets, parser.bad_checksums, parser.malformed, parser.discarded_bytes, parser.pending


def x4_outcome(stream: bytes, read: int = 64) -> str:
    """The X4 driver's handling of ``stream`` (parser and revolution assembly) in one line."""
    parser, assembler = ScanPacketParser(), RevolutionAssembler(X4Config())
    packets, pending = feed(parser, stream, [read] * (len(stream) // read + 1))
    scans = sum(assembler.add(packet, 0.0) is not None for packet in packets)
    return (
        f"{parser.packets} packets, {parser.bad_checksums} bad checksums, {parser.malformed} malformed, "
        f"{scans} scans, {assembler.overlong_revolutions} overlong revolutions, {assembler.orphan_packets} orphans; "
        f"pending ≤ {pending} B, {assembler.pending_samples} samples"
    )


def rvr_outcome(stream: bytes, read: int = 64) -> str:
    parser = RvrPacketParser()
    _, pending = feed(parser, stream, [read] * (len(stream) // read + 1))
    return (
        f"{parser.packets} packets, {parser.bad_checksums} bad checksums, {parser.malformed} malformed, "
        f"{parser.discarded_bytes} B discarded; pending ≤ {pending} B"
    )
