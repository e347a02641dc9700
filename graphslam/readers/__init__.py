"""Log readers: recorded logs in, time-ordered ``Odometry`` and ``Scan`` items out.

``open_log`` picks the reader from the file's content (and, for ROS 2
storage files, its extension); every reader is iterable and has ``stats``,
``has_odometry`` and ``description`` (see ``LogReader``).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

from common.types import Odometry, Scan
from graphslam.readers.carmen import FLASER_RANGE_MAX, CarmenReader
from graphslam.readers.errors import LogError
from graphslam.readers.limits import MAX_CHUNK_BYTES, MAX_LINE_BYTES
from graphslam.readers.rosbag import ROS2_SUFFIXES, RosbagReader, ros1_bag_version

__all__ = ["CarmenReader", "LogError", "LogReader", "RosbagReader", "open_log"]


class LogReader(Protocol):
    """What every reader offers.

    Iterating yields ``Odometry`` and ``Scan`` items in non-decreasing stamp
    order and fills ``stats`` on the way: items read by kind (``"scans"``,
    ``"odometry"``) and lines or messages skipped by reason (``"truncated
    line"``, ``"garbage line"``, ``"non-monotonic timestamp"``, ...);
    ``"bad range values"`` counts scans kept with some beams set to NaN.
    ``has_odometry`` is known before iterating.
    """

    stats: dict[str, int]
    has_odometry: bool
    description: str

    def __iter__(self) -> Iterator[Odometry | Scan]: ...


def open_log(
    path: str | Path,
    *,
    scan_topic: str | None = None,
    odom_topic: str | None = None,
    odom_frame: str = "odom",
    base_frame: str = "base_link",
    flaser_range_max: float = FLASER_RANGE_MAX,
    max_line_bytes: int = MAX_LINE_BYTES,
    max_chunk_bytes: int = MAX_CHUNK_BYTES,
) -> LogReader:
    """The reader for ``path``: a ROS 2 bag (directory, ``.db3``, ``.mcap``), a ROS 1 bag, or a CARMEN log.

    Topic and frame options apply to bags, ``flaser_range_max`` to CARMEN
    FLASER lines; longer CARMEN lines and larger inflated bag chunks than the
    caps are skipped and counted. Raises ``LogError`` (one line) when the log cannot be read.
    """
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file or directory")
    bag_options = dict(
        scan_topic=scan_topic, odom_topic=odom_topic, odom_frame=odom_frame, base_frame=base_frame,
        max_chunk_bytes=max_chunk_bytes,
    )
    if path.is_dir():
        if not (path / "metadata.yaml").exists():
            raise LogError(f"{path}: a directory but not a ROS 2 bag (no metadata.yaml)")
        return RosbagReader(path, **bag_options)
    try:
        if path.stat().st_size == 0:
            raise LogError(f"{path}: empty file")
        if path.suffix in ROS2_SUFFIXES:
            return RosbagReader(path, **bag_options)
        if path.suffix == ".bag" or ros1_bag_version(path) is not None:
            return RosbagReader(path, **bag_options)
        return CarmenReader(path, flaser_range_max=flaser_range_max, max_line_bytes=max_line_bytes)
    except (PermissionError, IsADirectoryError) as err:
        raise LogError(f"{path}: {err.strerror}") from None
