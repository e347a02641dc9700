"""ROS 1 and ROS 2 bags: ``sensor_msgs/LaserScan`` with ``nav_msgs/Odometry`` or tf ``odom → base_link``.

Bags are opened with rosbags' ``AnyReader`` through their index. A ROS 1 bag
whose index rosbags cannot use, or one in the older format 1.2 that rosbags
does not read, is read record by record in file order instead
(``graphslam.readers.ros1_records``). Odometry comes from the odometry topic,
or else from the tf chain ``odom → base_link`` (``graphslam.readers.tf_chain``; per-robot
frames ``rvr0/odom → rvr0/base_link`` count for the scan topic ``/rvr0/scan``).

Items are stamped with their header stamps (the bag's receive time when a
header stamp is zero). Header stamps of different topics arrive slightly out
of order (a scan is stamped when its sweep starts, odometry when it is sent),
so items pass through a short reorder buffer before the monotonic check.
"""

from __future__ import annotations

import functools
import heapq
import math
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

import apsw
import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag1.reader import decompressors as ROS1_DECOMPRESSORS
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.typesys import Stores, TypesysError, get_typestore

from common.types import Odometry, Scan
from graphslam.readers.errors import LogError
from graphslam.readers.limits import MAX_CHUNK_BYTES, OverCap, inflate
from graphslam.readers.ros1_records import UNDECODABLE, Ros1Records, ros1_bag_version
from graphslam.readers.tf_chain import TfChain, planar_pose, stamp_seconds

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")

REORDER_WINDOW = 1.0
"""Seconds of bag time an item may wait for earlier-stamped items from other topics."""
REORDER_CAPACITY = 2000
"""Most items held back, for bags whose header stamps and receive times are unrelated clocks."""

ROS2_SUFFIXES = (".db3", ".mcap")

# What rosbags raises on a damaged bag: a ROS 1 index or chunk (an AssertionError
# on laser_scan_matcher_demo.bag, whose index records state a wrong length; a
# RuntimeError from lz4), a malformed sqlite3 database (apsw), mcap sizes that
# overflow, or a damaged mcap record size, which rosbags allocates before reading
# (that one allocation fails; nothing else has been taken).
_BAG_DAMAGE = (
    AnyReaderError,
    Ros1ReaderError,
    Ros2ReaderError,
    apsw.Error,
    AssertionError,
    KeyError,
    MemoryError,
    OSError,
    OverflowError,
    RuntimeError,
    ValueError,
    EOFError,
    struct.error,
)


class IndexedBag:
    """A ROS 1 (format 2.0) or ROS 2 bag read in time order through rosbags' ``AnyReader``.

    ROS 1 chunks are inflated up to ``max_chunk_bytes``; reading stops at a larger one.
    """

    def __init__(self, path: Path, max_chunk_bytes: int = MAX_CHUNK_BYTES) -> None:
        self.path = path
        self.max_chunk_bytes = max_chunk_bytes
        with self._open() as reader:
            self.topics = {c.topic: c.msgtype for c in reader.connections}

    def _open(self) -> AnyReader:
        return AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))

    def messages(self, topics: Collection[str], stats: Counter) -> Iterator[tuple[str, int, Any]]:
        """``(topic, receive time ns, message)`` for the given topics; damage is counted, not raised."""
        try:
            with self._open() as reader:
                _cap_ros1_chunks(reader, self.max_chunk_bytes)
                connections = [c for c in reader.connections if c.topic in topics]
                for connection, time_ns, raw in reader.messages(connections=connections):
                    try:
                        message = reader.deserialize(raw, connection.msgtype)
                    except UNDECODABLE:
                        stats["undecodable message"] += 1
                        continue
                    yield connection.topic, time_ns, message
        except OverCap:
            stats["oversized chunk"] += 1
        except _BAG_DAMAGE:
            stats["unreadable bag data"] += 1


def _cap_ros1_chunks(reader: AnyReader, limit: int) -> None:
    """Make rosbags inflate each ROS 1 chunk incrementally up to ``limit`` (``OverCap`` past it).

    rosbags inflates a chunk whole with ``bz2.decompress``, however large it gets;
    its per-bag chunk table names the decompressor, which is swapped here.
    """
    names = {function: name for name, function in ROS1_DECOMPRESSORS.items()}
    for bag in reader.readers:
        if isinstance(bag, Ros1Reader):
            bag.chunks = {
                position: chunk._replace(decompressor=functools.partial(inflate, names[chunk.decompressor], limit=limit))
                for position, chunk in bag.chunks.items()
            }


def namespace(topic: str) -> str:
    """``/rvr0/scan`` -> ``rvr0``; ``/scan`` -> ``""``."""
    return topic.strip("/").rpartition("/")[0]


def _select_topic(
    path: Path, topics: dict[str, str], msgtype: str, named: str | None, what: str, near: str | None = None
) -> str | None:
    """The topic of ``msgtype`` to read: the one named, else the only one, else the only one in the
    namespace of topic ``near`` (``/rvr0/odom`` for ``/rvr0/scan``); None if there is none."""
    candidates = sorted(t for t, ty in topics.items() if ty == msgtype)
    if named is not None:
        name = named if named.startswith("/") else "/" + named
        if name not in candidates:
            available = ", ".join(candidates) or "none"
            raise LogError(f"{path}: no {what} topic {named!r} in the bag ({what} topics: {available})")
        return name
    if len(candidates) > 1 and near is not None:
        same = [t for t in candidates if namespace(t) == namespace(near)]
        if len(same) == 1:
            return same[0]
    if len(candidates) > 1:
        option = "--scan-topic" if what == "LaserScan" else "--odom-topic"
        raise LogError(f"{path}: several {what} topics ({', '.join(candidates)}): choose one with {option}")
    return candidates[0] if candidates else None


def open_bag(path: Path, max_chunk_bytes: int = MAX_CHUNK_BYTES) -> tuple[IndexedBag | Ros1Records, str]:
    """The bag and a phrase saying how it is read."""
    if path.is_dir() or path.suffix in ROS2_SUFFIXES:
        try:
            return IndexedBag(path, max_chunk_bytes), "ROS 2 bag"
        except (*_BAG_DAMAGE, TypesysError) as err:
            raise LogError(f"{path}: unreadable ROS 2 bag ({_one_line(err)})") from None
    version = ros1_bag_version(path)
    if version is None:
        raise LogError(f"{path}: not a ROS bag (no '#ROSBAG V2.0' first line)")
    if version == "2.0" and path.suffix == ".bag":
        try:
            return IndexedBag(path, max_chunk_bytes), "ROS 1 bag"
        except (*_BAG_DAMAGE, TypesysError) as err:
            how = f"ROS 1 bag, read record by record (index unusable: {_one_line(err)})"
            return Ros1Records(path, max_chunk_bytes), how
    return Ros1Records(path, max_chunk_bytes), f"ROS 1 bag format {version}, read record by record"


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


class RosbagReader:
    """Iterates a bag's scans and odometry as ``Scan`` and ``Odometry`` items in time order."""

    def __init__(
        self,
        path: str | Path,
        *,
        scan_topic: str | None = None,
        odom_topic: str | None = None,
        odom_frame: str = "odom",
        base_frame: str = "base_link",
        max_chunk_bytes: int = MAX_CHUNK_BYTES,
    ) -> None:
        self.path = Path(path)
        self._bag, how = open_bag(self.path, max_chunk_bytes)
        topics = self._bag.topics
        scan = _select_topic(self.path, topics, SCAN_TYPE, scan_topic, "LaserScan")
        if scan is None:
            listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items())) or "no topics"
            raise LogError(f"{self.path}: no sensor_msgs/LaserScan topic in the bag ({listing})")
        self.scan_topic: str = scan
        self.odom_topic = _select_topic(self.path, topics, ODOMETRY_TYPE, odom_topic, "Odometry", near=scan)
        tf_topics = sorted(t for t, ty in topics.items() if ty in TF_TYPES)
        self.tf_topics = tf_topics if self.odom_topic is None else []
        self.odom_frame, self.base_frame = odom_frame, base_frame
        dynamic_tf = [t for t in self.tf_topics if not t.endswith("tf_static")]
        self.has_odometry = self.odom_topic is not None or bool(dynamic_tf)
        if self.odom_topic is not None:
            odometry = f"odometry on {self.odom_topic}"
        elif dynamic_tf:
            odometry = f"odometry from tf {odom_frame} → {base_frame} on {', '.join(dynamic_tf)}"
        else:
            odometry = "no odometry"
        self.description = f"{self.path.name}: {how}; scans on {self.scan_topic}, {odometry}"
        self.stats: dict[str, int] = {}

    def __iter__(self) -> Iterator[Odometry | Scan]:
        stats: Counter = Counter()
        self.stats = stats
        tf = TfChain(self.odom_frame, self.base_frame, namespace(self.scan_topic))
        topics = {self.scan_topic, *self.tf_topics}
        if self.odom_topic is not None:
            topics.add(self.odom_topic)
        pending: list[tuple[float, int, Odometry | Scan]] = []
        last_stamp = -math.inf
        sequence = 0

        def release(until: float) -> Iterator[Odometry | Scan]:
            nonlocal last_stamp
            while pending and (pending[0][0] <= until or len(pending) > REORDER_CAPACITY):
                stamp, _, item = heapq.heappop(pending)
                if stamp < last_stamp:
                    stats["non-monotonic timestamp"] += 1
                    continue
                last_stamp = stamp
                stats["scans" if isinstance(item, Scan) else "odometry"] += 1
                yield item

        for topic, time_ns, message in self._bag.messages(topics, stats):
            bag_time = time_ns * 1e-9
            for item in self._items(topic, message, bag_time, tf, stats):
                heapq.heappush(pending, (item.stamp, sequence, item))
                sequence += 1
            yield from release(bag_time - REORDER_WINDOW)
        yield from release(math.inf)

    def _items(
        self, topic: str, message: Any, bag_time: float, tf: TfChain, stats: Counter
    ) -> Iterator[Odometry | Scan]:
        try:
            if topic == self.scan_topic:
                yield self._scan(message, bag_time, stats)
            elif topic == self.odom_topic:
                pose = planar_pose(message.pose.pose.position, message.pose.pose.orientation)
                yield Odometry(_header_stamp(message, bag_time), pose)
            else:
                update = tf.update(message.transforms, emit=not topic.endswith("tf_static"))
                if update is not None:
                    stamp, pose = update
                    yield Odometry(stamp if stamp > 0.0 else bag_time, pose)
        except (AttributeError, ValueError, TypeError):
            stats["garbage message"] += 1

    @staticmethod
    def _scan(message: Any, bag_time: float, stats: Counter) -> Scan:
        values = (message.angle_min, message.angle_increment, message.range_min, message.range_max)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("scan geometry is not finite")
        with np.errstate(invalid="ignore"):  # garbled bytes may cast to NaN: beams without a return, as NaN always is
            ranges = np.array(message.ranges, dtype=float)
            negative = ranges < 0.0
        if negative.any():
            ranges[negative] = np.nan
            stats["bad range values"] += 1
        return Scan(
            _header_stamp(message, bag_time),
            ranges,
            float(message.angle_min),
            float(message.angle_increment),
            float(message.range_min),
            float(message.range_max),
        )


def _header_stamp(message: Any, bag_time: float) -> float:
    stamp = stamp_seconds(message.header.stamp)
    return stamp if stamp > 0.0 else bag_time
