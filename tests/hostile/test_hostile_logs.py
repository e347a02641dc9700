"""Hostile logs (issue 10, finding 9): every one is read with its damage skipped and counted, or
refused with one ``LogError`` line, and no line or chunk decides how much memory the reader takes."""

from __future__ import annotations

import tracemalloc
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from typer.testing import CliRunner

from cli.app import app
from graphslam.readers import LogError, open_log
from graphslam.readers.ros1_records import Ros1Records
from tests.hostile import log_attacks as attacks
from tests.test_rosbag import Messages, write_bag

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
MiB = 1 << 20


def read_measured(path: Path, **options) -> tuple[object, int, int]:
    """``(reader, items, peak traced bytes)`` of reading ``path`` to its end."""
    tracemalloc.start()
    try:
        reader = open_log(path, **options)
        items = sum(1 for _ in reader)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return reader, items, peak


def test_one_beam_flaser_is_skipped_and_map_fails_in_one_line(tmp_path):
    log = attacks.one_beam_log(tmp_path / "x.clf")
    reader = open_log(log)
    assert list(reader) == [] and reader.stats == {"garbage line": 1}
    result = CliRunner().invoke(app, ["map", str(log), "--out", str(tmp_path / "o"), "--no-progress"])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit)
    assert "no usable scans (1 garbage line)" in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1


def test_overlong_gzip_line_is_skipped_with_memory_bounded_by_the_cap(tmp_path):
    log = attacks.long_line_log(tmp_path / "long.clf.gz", 16 * MiB)
    assert log.stat().st_size < 100_000  # a small file ...
    reader, items, peak = read_measured(log, max_line_bytes=64 * 1024)
    assert reader.stats["overlong line"] == 1 and reader.stats["scans"] == 6 and items == 12
    assert peak < 2 * MiB  # ... whose 16 MiB line is never held


@pytest.mark.parametrize("indexed", [True, False], ids=["rosbags-index", "record-walker"])
def test_bz2_chunk_bomb_is_refused_past_the_cap(tmp_path, indexed):
    bag = attacks.bomb_bag(tmp_path / "bomb.bag", 16 * MiB, indexed=indexed)
    assert bag.stat().st_size < 100_000
    reader, _, peak = read_measured(bag, max_chunk_bytes=MiB)
    assert reader.stats["oversized chunk"] == 1
    assert peak < 8 * MiB  # 16 MiB inflated before: 4 GB for the 2 GiB chunk
    # The index reader stops at the bomb (rosbags cannot step over a chunk); the walker steps over it.
    assert reader.stats["scans"] == (4 if indexed else 24)


def test_chunk_cap_keeps_ordinary_compressed_bags_whole(tmp_path):
    for compression in (Writer1.CompressionFormat.BZ2, Writer1.CompressionFormat.LZ4):
        bag = write_bag(tmp_path / f"{compression.name}.bag", True, compression=compression, chunk_bytes=4000)
        reader = open_log(bag, max_chunk_bytes=64 * 1024)
        assert sum(1 for _ in reader) == 60 and reader.stats == {"scans": 20, "odometry": 40}


def test_damaged_record_length_allocates_nothing_and_keeps_what_came_before(tmp_path):
    bag = attacks.damaged_length_bag(tmp_path / "length.bag")
    reader, _, peak = read_measured(bag)
    assert "record by record" in reader.description
    assert reader.stats["truncated or damaged record"] == 1 and reader.stats["scans"] > 0
    assert peak < 4 * MiB  # the stated 4 GiB was once read (MemoryError)


@pytest.mark.parametrize(
    "build",
    [lambda d: attacks.corrupt_lz4_bag(d.with_name("lz4.bag")), attacks.corrupt_sqlite_bag],
    ids=["ros1-lz4-RuntimeError", "ros2-sqlite-CorruptError"],
)
def test_damage_found_mid_read_is_counted_not_raised(tmp_path, build):
    reader, _, peak = read_measured(build(tmp_path / "bag"))
    assert reader.stats["unreadable bag data"] == 1 and reader.stats["scans"] > 0
    assert peak < 8 * MiB


def test_mcap_record_of_absurd_size_is_one_line_error(tmp_path):
    with pytest.raises(LogError, match="unreadable ROS 2 bag") as info:
        open_log(attacks.huge_record_mcap(tmp_path / "bag"))
    assert "\n" not in str(info.value)


def _written_bags(work: Path) -> list[Path]:
    bags = [
        write_bag(work / "plain.bag", True, odometry="tf", chunk_bytes=4000),
        write_bag(work / "bz2.bag", True, compression=Writer1.CompressionFormat.BZ2, chunk_bytes=4000),
        write_bag(work / "lz4.bag", True, compression=Writer1.CompressionFormat.LZ4, chunk_bytes=4000),
    ]
    for storage, suffix in ((StoragePlugin.SQLITE3, "db3"), (StoragePlugin.MCAP, "mcap")):
        bags.append(next(write_bag(work / suffix, False, compression=storage).glob(f"*.{suffix}")))
    return bags


def _assert_no_crash(outcomes) -> None:
    crashes = {outcome: n for outcome, n in outcomes.items() if outcome not in ("read", "LogError")}
    assert not crashes, crashes


def test_fuzzed_written_bags_never_crash(tmp_path):
    """Truncations and byte mutations of ROS 1 (plain, bz2, lz4) and ROS 2 (sqlite3, mcap) bags."""
    rng = np.random.default_rng(10)
    for bag in _written_bags(tmp_path):
        outcomes = attacks.fuzz(bag, tmp_path, rng, 16)
        _assert_no_crash(outcomes)
        assert sum(outcomes.values()) == 16


@pytest.mark.parametrize("name", ["laser_scan_matcher_demo.bag", "laser_scan_sparsifier_demo.bag"])
def test_fuzzed_shared_bags_never_crash(tmp_path, name):
    bag = SHARED / name
    if not bag.exists():
        pytest.skip(f"shared data file {name} not present (../shared/data)")
    _assert_no_crash(attacks.fuzz(bag, tmp_path, np.random.default_rng(9), 10))


@pytest.mark.slow
def test_fuzzed_bags_at_length_never_crash(tmp_path):
    """The issue's scale: 425 damaged bags."""
    bags = _written_bags(tmp_path) + [p for p in sorted(SHARED.glob("*.bag"))]
    rng = np.random.default_rng(425)
    for bag in bags:
        _assert_no_crash(attacks.fuzz(bag, tmp_path, rng, 425 // len(bags) + 1))


def test_record_over_the_cap_is_stepped_over_unread(tmp_path):
    """A plain bag whose second chunk holds a 400 kB scan: over a 64 KiB cap, the walker skips just that chunk."""
    bag = tmp_path / "big.bag"
    m = Messages(True)
    with Writer1(bag) as writer:
        writer.chunk_threshold = 8000  # about 17 scans of 90 beams; the big scan closes the second chunk
        connection = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=m.store)
        for k in range(40):
            ranges = np.full(100_000 if k == 20 else 90, 2.0, dtype=np.float32)
            writer.write(connection, 10**10 + k * 10**8, m.serialize(m.scan(10.0 + 0.1 * k, ranges)))
    tracemalloc.start()
    messages = list(Ros1Records(bag, max_chunk_bytes=64 * 1024).messages({"/scan"}, stats := Counter()))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert stats == {"oversized record": 1}
    assert 20 <= len(messages) < 40 and all(len(message.ranges) == 90 for _, _, message in messages)
    assert peak < 2 * MiB
