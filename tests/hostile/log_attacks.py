"""Hostile logs, built on demand for tests/hostile/test_hostile_logs.py and benchmarks/hostile_logs.py.

Each builder writes one attack of issue 10 (finding 9) into the given path and
returns the path to read: a log the product must read (skipping and counting
what is bad) or refuse with one ``LogError`` line, within bounded memory.
"""

from __future__ import annotations

import bz2
import functools
import gzip
import struct
from collections import Counter
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin

from graphslam.readers import LogError, open_log
from tests.test_rosbag import BEAMS, Messages, write_bag

ONE_BEAM_FLASER = "FLASER 1 1.0 0 0 0 0 0 0 1.0 h 1.0\n"
"""The issue's reproduction: one beam, whose angular spacing once divided by zero."""
_PIECE = 1 << 20


def flaser(i: int, beams: int = 181) -> str:
    """A valid FLASER line at stamp ``i`` with ``beams`` readings of 2 m."""
    t = f"{1.0 + i:.1f}"
    return f"FLASER {beams} {'2.0 ' * beams}{0.1 * i:.1f} 0 0 {0.1 * i:.1f} 0 0 {t} host {t}\n"


def outcome(path: Path, **options) -> str:
    """The product's reading of ``path`` in one line: the ``LogError``, or what was read and skipped."""
    try:
        reader = open_log(path, **options)
        items = sum(1 for _ in reader)
    except LogError as err:
        return f"LogError: {err}"
    skipped = ", ".join(f"{reason} {n}" for reason, n in sorted(reader.stats.items()) if reason not in ("scans", "odometry"))
    return f"{items} items, {reader.stats.get('scans', 0)} scans; skipped: {skipped or 'none'}"


def one_beam_log(path: Path) -> Path:
    path.write_text(ONE_BEAM_FLASER)
    return path


def long_line_log(path: Path, line_bytes: int) -> Path:
    """A gzip CARMEN log: three valid lines, one FLASER line of ``line_bytes``, three valid lines.

    Written in pieces, so building it costs no memory either; 100 MiB gzip to ~99 KiB.
    """
    with gzip.open(path, "wt") as f:
        f.writelines(flaser(i) for i in range(3))
        f.write("FLASER 1000000 ")
        for _ in range(line_bytes // _PIECE):
            f.write("1 " * (_PIECE // 2))
        f.write("\n")
        f.writelines(flaser(i) for i in range(3, 6))
    return path


@functools.cache
def _bz2_zeros(size: int) -> bytes:
    compressor = bz2.BZ2Compressor(9)
    zeros = bytes(min(size, _PIECE))
    out = [compressor.compress(zeros) for _ in range(size // len(zeros))]
    return b"".join(out) + compressor.flush()


def bomb_bag(path: Path, inflated_bytes: int, *, indexed: bool = True, scans: int = 30) -> Path:
    """A bz2 ROS 1 bag of ``scans`` scans whose second chunk is a bz2 stream of ``inflated_bytes`` zeros.

    ``indexed=False`` cuts the index off (the product then walks the records).
    """
    m = Messages(True)
    bomb = _bz2_zeros(inflated_bytes)
    chunks = 0

    def compress(data: bytes) -> bytes:
        nonlocal chunks
        chunks += 1
        return bomb if chunks == 2 else bz2.compress(data, 9)

    writer = Writer1(path)
    writer.set_compression(Writer1.CompressionFormat.BZ2)
    writer.chunk_threshold = 4 * (BEAMS * 4 + 200)  # about four scans per chunk
    with writer:
        writer.compressor = compress
        connection = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=m.store)
        for k in range(scans):
            ranges = np.full(BEAMS, 2.0, dtype=np.float32)
            writer.write(connection, 10**10 + k * 10**8, m.serialize(m.scan(10.0 + 0.1 * k, ranges)))
    if not indexed:
        positions = _chunk_positions(path)
        path.write_bytes(path.read_bytes()[: positions[-1]])
    return path


def _chunk_positions(path: Path) -> list[int]:
    with Reader1(path) as reader:
        return sorted(reader.chunks)


def damaged_length_bag(path: Path) -> Path:
    """An unindexed ROS 1 bag whose third chunk states a data length of almost 4 GiB."""
    write_bag(path, True, odometry="none", scans=40, chunk_bytes=2000)
    positions = _chunk_positions(path)
    data = bytearray(path.read_bytes()[: positions[-1]])
    (header_length,) = struct.unpack_from("<I", data, positions[2])
    struct.pack_into("<I", data, positions[2] + 4 + header_length, 0xFFFFFFF0)
    path.write_bytes(bytes(data))
    return path


def corrupt_lz4_bag(path: Path) -> Path:
    """An indexed lz4 ROS 1 bag with garbage in the middle of its second chunk's frame."""
    write_bag(path, True, odometry="none", scans=40, compression=Writer1.CompressionFormat.LZ4, chunk_bytes=2000)
    at = _chunk_positions(path)[1] + 120
    data = bytearray(path.read_bytes())
    data[at : at + 24] = b"\xff" * 24
    path.write_bytes(bytes(data))
    return path


def corrupt_sqlite_bag(directory: Path) -> Path:
    """A ROS 2 sqlite3 bag whose last page has a damaged b-tree header: it opens, then fails mid-read."""
    write_bag(directory, False, odometry="none", scans=200)
    db = next(directory.glob("*.db3"))
    data = bytearray(db.read_bytes())
    data[len(data) - 4096 + 8] ^= 0xFF  # sqlite3 pages are 4 KiB; byte 8 of a page header
    db.write_bytes(bytes(data))
    return db


def huge_record_mcap(directory: Path) -> Path:
    """A ROS 2 mcap file whose first summary record states a length of 2^62 bytes."""
    write_bag(directory, False, odometry="none", compression=StoragePlugin.MCAP)
    mcap = next(directory.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    footer = len(data) - 8 - 29  # before the closing magic: opcode (1), length (8), three fields (20)
    (summary_start,) = struct.unpack_from("<Q", data, footer + 9)
    struct.pack_into("<Q", data, summary_start + 1, 1 << 62)
    mcap.write_bytes(bytes(data))
    return mcap


def mutations(data: bytes, rng: np.random.Generator, count: int) -> list[bytes]:
    """``count`` damaged copies of ``data``: cut at a random length, or 1 to 8 random bytes overwritten."""
    out = []
    for k in range(count):
        if k % 2 == 0:
            out.append(data[: int(rng.integers(1, len(data)))])
            continue
        damaged = bytearray(data)
        for at in rng.integers(0, len(data), int(rng.integers(1, 9))):
            damaged[at] = int(rng.integers(0, 256))
        out.append(bytes(damaged))
    return out


def fuzz(base: Path, work: Path, rng: np.random.Generator, count: int) -> Counter:
    """Outcomes of reading ``count`` mutations of the bag file ``base``: "LogError", "read", or the crash."""
    outcomes: Counter = Counter()
    for k, damaged in enumerate(mutations(base.read_bytes(), rng, count)):
        path = work / f"{k}-{base.name}"
        path.write_bytes(damaged)
        try:
            sum(1 for _ in open_log(path))
            outcomes["read"] += 1
        except LogError:
            outcomes["LogError"] += 1
        except Exception as err:  # noqa: BLE001 - what the fuzzer is looking for
            outcomes[f"{type(err).__name__} on {path.name}"] += 1
        path.unlink()
    return outcomes
