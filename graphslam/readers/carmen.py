"""CARMEN text logs (``.clf``, ``.log``, plain or gzip-compressed).

Records read (field layouts as in the logs' own headers):

* ``ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp``
* ``FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp``
* ``ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
  remission_mode n r1..rn m e1..em laser_x laser_y laser_theta robot_x robot_y robot_theta
  tv rv forward_safety_dist side_safety_dist turn_axis ipc_timestamp ipc_hostname logger_timestamp``
* ``RAWLASER1`` as ``ROBOTLASER1`` up to the remissions, then
  ``ipc_timestamp ipc_hostname logger_timestamp`` (no pose).

Stamps are the ``ipc_timestamp`` fields. Wheel odometry comes from the
``ODOM`` lines when the log has any, otherwise from the laser records' robot
pose (FLASER ``odom_*``, ROBOTLASER1 ``robot_*``) unless those are all zero.
A log may carry the front laser twice (e.g. FLASER and ROBOTLASER1); only one
kind is read, the most frequent (ties go to the earlier of ``LASER_RECORDS``),
and lines of the others are counted as "unused laser record".
"""

from __future__ import annotations

import gzip
import math
import re
import zlib
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from common.types import Odometry, Pose2, Scan, wrap_angle
from graphslam.readers.errors import LogError
from graphslam.readers.limits import MAX_LINE_BYTES, bounded_lines

FLASER_RANGE_MAX = 80.0
"""FLASER lines do not state the laser's range limit; SICK logs code "no return" as 81.83 or 81.91."""

LASER_RECORDS = ("ROBOTLASER1", "FLASER", "RAWLASER1")
"""Laser record kinds read, in order of preference when a log holds as many of several."""

_RECORD_NAME = re.compile(r"[A-Z][A-Z0-9_]*")
_GZIP_MAGIC = b"\x1f\x8b"
_STREAM_ERRORS = (EOFError, OSError, zlib.error)  # a cut or corrupt gzip stream


class _TruncatedLine(Exception):
    pass


def flaser_angle_increment(n: int) -> float:
    """Beam spacing of an ``n``-beam FLASER, whose beams span 180° starting at -90°.

    Odd counts (181, 361) put a beam on both ends of the half circle, so the
    field has ``n - 1`` gaps (1°, 0.5°); even counts (180, 360) divide it into
    ``n`` steps (1°, 0.5°), the last beam one step short of +90°.
    """
    return math.pi / (n - 1) if n % 2 == 1 else math.pi / n


def is_gzip(path: Path) -> bool:
    with path.open("rb") as f:
        return f.read(2) == _GZIP_MAGIC


def _open_text(path: Path) -> IO[str]:
    if is_gzip(path):
        return gzip.open(path, "rt", errors="replace")
    return path.open("r", errors="replace")


def _need(fields: list[str], count: int) -> None:
    if len(fields) < count:
        raise _TruncatedLine


def _stamp(text: str) -> float:
    stamp = float(text)
    if not math.isfinite(stamp):
        raise ValueError("stamp is not finite")
    return stamp


def _pose(fields: list[str], start: int) -> Pose2:
    x, y, theta = (float(v) for v in fields[start : start + 3])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
        raise ValueError("pose is not finite")
    return Pose2(x, y, wrap_angle(theta))


def _ranges(fields: list[str], start: int, n: int) -> np.ndarray:
    """Parsed readings with NaN for the unusable ones (non-finite or negative)."""
    ranges = np.array(fields[start : start + n], dtype=float)
    with np.errstate(invalid="ignore"):
        ranges[~np.isfinite(ranges) | (ranges < 0.0)] = np.nan
    return ranges


def _count(text: str, least: int = 1) -> int:
    n = int(text)
    if n < least:
        raise ValueError("too few readings")
    return n


@dataclass
class _Survey:
    """What a first pass over the log finds: record counts and whether laser poses move."""

    records: Counter[str] = field(default_factory=Counter)
    moving_laser_pose: set[str] = field(default_factory=set)


@dataclass(frozen=True, slots=True)
class _Record:
    stamp: float
    pose: Pose2 | None
    scan: Scan | None


def _records(lines: Iterable[str | None]) -> Iterator[list[str] | None]:
    """The whitespace-split fields of every line that is neither blank nor a ``#`` comment.

    ``None`` stands for a line over the length cap (see ``bounded_lines``).
    """
    for line in lines:
        if line is None:
            yield None
            continue
        fields = line.split()
        if fields and not fields[0].startswith("#"):
            yield fields


class CarmenReader:
    """Iterates a CARMEN log as ``Odometry`` and ``Scan`` items in time order."""

    def __init__(
        self, path: str | Path, *, flaser_range_max: float = FLASER_RANGE_MAX, max_line_bytes: int = MAX_LINE_BYTES
    ) -> None:
        self.path = Path(path)
        self.flaser_range_max = flaser_range_max
        self.max_line_bytes = max_line_bytes
        survey = self._survey()
        if not survey.records:
            raise LogError(f"{self.path}: empty log (no records, only comments or blank lines)")
        laser = max(LASER_RECORDS, key=lambda kind: survey.records[kind])  # ties: the earlier kind
        if not survey.records[laser]:
            raise LogError(
                f"{self.path}: not a CARMEN laser log (no FLASER, ROBOTLASER1 or RAWLASER1 lines)"
            )
        self.laser_record = laser
        if survey.records["ODOM"]:
            self.odometry_source: str | None = "ODOM"
        elif laser in survey.moving_laser_pose:
            self.odometry_source = laser
        else:
            self.odometry_source = None
        self.has_odometry = self.odometry_source is not None
        self.stats: dict[str, int] = {}
        if self.odometry_source is None:
            odometry = "no odometry"
        elif self.odometry_source == "ODOM":
            odometry = "odometry from ODOM lines"
        else:
            odometry = f"odometry from the {laser} pose fields"
        self.description = (
            f"CARMEN log {self.path.name}: {survey.records[laser]} {laser} scans, {odometry}"
        )

    def _survey(self) -> _Survey:
        survey = _Survey()
        try:
            with _open_text(self.path) as text:
                for fields in _records(bounded_lines(text, self.max_line_bytes)):
                    if fields is None:
                        continue
                    kind = fields[0]
                    survey.records[kind] += 1
                    if kind in ("FLASER", "ROBOTLASER1") and kind not in survey.moving_laser_pose:
                        pose = self._robot_pose(fields)
                        if pose is not None and pose != Pose2(0.0, 0.0, 0.0):
                            survey.moving_laser_pose.add(kind)
        except _STREAM_ERRORS:
            pass  # the iteration counts the damage; the survey keeps what it saw
        return survey

    def _robot_pose(self, fields: list[str]) -> Pose2 | None:
        """The robot pose of a FLASER or ROBOTLASER1 line, None when it does not parse."""
        try:
            record = self._parse(fields)
        except (ValueError, _TruncatedLine):
            return None
        return record.pose

    def __iter__(self) -> Iterator[Odometry | Scan]:
        stats: Counter = Counter()
        self.stats = stats
        last_stamp = -math.inf
        try:
            with _open_text(self.path) as text:
                for fields in _records(bounded_lines(text, self.max_line_bytes)):
                    if fields is None:
                        stats["overlong line"] += 1
                        continue
                    kind = fields[0]
                    if kind != "ODOM" and kind not in LASER_RECORDS:
                        stats["unknown record" if _RECORD_NAME.fullmatch(kind) else "garbage line"] += 1
                        continue
                    if kind in LASER_RECORDS and kind != self.laser_record:
                        stats["unused laser record"] += 1
                        continue
                    try:
                        record = self._parse(fields)
                    except _TruncatedLine:
                        stats["truncated line"] += 1
                        continue
                    except ValueError:
                        stats["garbage line"] += 1
                        continue
                    if record.stamp < last_stamp:
                        stats["non-monotonic timestamp"] += 1
                        continue
                    last_stamp = record.stamp
                    if record.pose is not None and kind == self.odometry_source:
                        stats["odometry"] += 1
                        yield Odometry(record.stamp, record.pose)
                    if record.scan is not None:
                        if np.isnan(record.scan.ranges).any():
                            stats["bad range values"] += 1
                        stats["scans"] += 1
                        yield record.scan
        except _STREAM_ERRORS:
            stats["truncated file"] += 1

    def _parse(self, fields: list[str]) -> _Record:
        """One record line; ``ValueError`` when a field does not parse, ``_TruncatedLine`` when short."""
        kind = fields[0]
        if kind == "ODOM":
            _need(fields, 8)
            return _Record(_stamp(fields[7]), _pose(fields, 1), None)
        if kind == "FLASER":
            _need(fields, 2)
            n = _count(fields[1], least=2)  # one beam has no spacing to span the half circle with
            _need(fields, n + 9)
            stamp = _stamp(fields[n + 8])
            scan = Scan(
                stamp,
                _ranges(fields, 2, n),
                angle_min=-math.pi / 2.0,
                angle_increment=flaser_angle_increment(n),
                range_min=0.0,
                range_max=self.flaser_range_max,
            )
            return _Record(stamp, _pose(fields, n + 5), scan)
        # ROBOTLASER1 and RAWLASER1 share the laser description and the readings.
        _need(fields, 10)
        start_angle, resolution, max_range = float(fields[2]), float(fields[4]), float(fields[5])
        n = _count(fields[8])
        _need(fields, n + 10)
        m = int(fields[n + 9])
        if m < 0:
            raise ValueError("negative remission count")
        base = n + 10 + m
        if not (math.isfinite(start_angle) and math.isfinite(resolution) and resolution > 0.0):
            raise ValueError("bad beam geometry")
        if not (math.isfinite(max_range) and max_range > 0.0):
            max_range = self.flaser_range_max
        robot = kind == "ROBOTLASER1"
        stamp_index = base + 11 if robot else base
        _need(fields, stamp_index + 1)
        stamp = _stamp(fields[stamp_index])
        scan = Scan(stamp, _ranges(fields, 9, n), start_angle, resolution, 0.0, max_range)
        return _Record(stamp, _pose(fields, base + 3) if robot else None, scan)
