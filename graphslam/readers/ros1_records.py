"""ROS 1 bags read record by record in file order, without their index (formats 1.2 and 2.0).

For bags whose index rosbags cannot use, or in the format 1.2 it does not read:
records are walked from the version line on, chunks decompressed in memory,
and messages deserialised with ROS 1 Noetic's typestore, completed from the
message definitions stored in the bag.
"""

from __future__ import annotations

import io
import re
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from rosbags.highlevel import AnyReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype

from graphslam.readers.errors import LogError
from graphslam.readers.limits import MAX_CHUNK_BYTES, OverCap, inflate

UNDECODABLE = (AnyReaderError, SerdeError, ValueError, IndexError, KeyError, struct.error)
"""What deserialising one message can raise; such messages are counted and skipped."""


class Ros1Records:
    """A ROS 1 bag read record by record in file order, without its index.

    Format 2.0: chunk records (compression none, bz2 or lz4) holding connection
    and message data records. Format 1.2: no chunks; message definition records
    and message data records that name their topic and type. Index records are
    stepped over by their entry count rather than their stated data length,
    which is what is wrong in bags that trip index readers. A record or an
    inflated chunk over ``max_chunk_bytes`` is skipped and counted.
    """

    OP_MSG_DEF = 1  # format 1.2
    OP_MSG_DATA = 2
    OP_INDEX_DATA = 4
    OP_CHUNK = 5
    OP_CONNECTION = 7

    def __init__(self, path: Path, max_chunk_bytes: int = MAX_CHUNK_BYTES) -> None:
        self.path = path
        self.max_chunk_bytes = max_chunk_bytes
        self.version = ros1_bag_version(path)
        if self.version not in ("2.0", "1.2"):
            raise LogError(f"{path}: ROS bag format {self.version} is not supported (only 1.2 and 2.0)")
        self.topics: dict[str, str] = {}
        definitions: dict[str, str] = {}
        for topic, msgtype, definition in self._connections(Counter()):
            self.topics.setdefault(topic, msgtype)
            if definition:
                definitions.setdefault(msgtype, definition)
        if not self.topics:
            raise LogError(f"{path}: no readable connection records (empty, cut short or damaged bag)")
        self.typestore = _typestore_from_definitions(definitions)

    def messages(self, topics: Collection[str], stats: Counter) -> Iterator[tuple[str, int, Any]]:
        """``(topic, record time ns, message)`` in file order; damage is counted, not raised."""
        connections: dict[int, tuple[str, str]] = {}
        for op, header, data in self._records(stats):
            try:
                if op == self.OP_CONNECTION:
                    topic, msgtype, _ = self._connection(header, data)
                    connections[_uint32(header["conn"])] = (topic, msgtype)
                    continue
                if op != self.OP_MSG_DATA:
                    continue
                if "conn" in header:  # format 2.0
                    topic, msgtype = connections[_uint32(header["conn"])]
                    time_ns = _time_ns(header["time"])
                else:  # format 1.2
                    topic = _topic(header["topic"])
                    msgtype = normalize_msgtype(header["type"].decode())
                    time_ns = _uint32(header["sec"]) * 10**9 + _uint32(header["nsec"])
            except (KeyError, ValueError, struct.error):
                stats["damaged record"] += 1
                continue
            if topic not in topics:
                continue
            try:
                message = self.typestore.deserialize_ros1(data, msgtype)
            except (*UNDECODABLE, TypesysError):
                stats["undecodable message"] += 1
                continue
            yield topic, time_ns, message

    def _connections(self, stats: Counter) -> Iterator[tuple[str, str, str]]:
        for op, header, data in self._records(stats):
            try:
                if op == self.OP_CONNECTION:
                    yield self._connection(header, data)
                elif op in (self.OP_MSG_DEF, self.OP_MSG_DATA) and "type" in header:
                    definition = header.get("def", b"").decode(errors="replace")
                    yield _topic(header["topic"]), normalize_msgtype(header["type"].decode()), definition
            except (KeyError, ValueError, struct.error):
                stats["damaged record"] += 1

    @staticmethod
    def _connection(header: dict[str, bytes], data: bytes) -> tuple[str, str, str]:
        fields = _header_fields(data)
        return (
            _topic(header["topic"]),
            normalize_msgtype(fields["type"].decode()),
            fields.get("message_definition", b"").decode(errors="replace"),
        )

    def _records(self, stats: Counter) -> Iterator[tuple[int, dict[str, bytes], bytes]]:
        """Every record of the file, chunk contents inlined, as ``(op, header fields, data)``."""
        with self.path.open("rb") as f:
            f.readline()  # the version line
            for op, header, data in _read_records(f, stats, self.max_chunk_bytes):
                if op != self.OP_CHUNK:
                    yield op, header, data
                    continue
                compression = header.get("compression", b"none").decode(errors="replace")
                try:
                    content = inflate(compression, data, self.max_chunk_bytes)
                except OverCap:
                    stats["oversized chunk"] += 1
                    continue
                except (OSError, ValueError, RuntimeError, EOFError):  # bz2, lz4: corrupt or cut
                    stats["unreadable chunk"] += 1
                    continue
                yield from _read_records(io.BytesIO(content), stats, self.max_chunk_bytes)


def ros1_bag_version(path: Path) -> str | None:
    """``"2.0"``, ``"1.2"`` ... from a ROS 1 bag's first line, None when it is not one."""
    with path.open("rb") as f:
        line = f.readline(64)
    match = re.fullmatch(rb"#ROS(?:BAG|RECORD) V(\d+)\.(\d+)\n", line)
    return f"{int(match[1])}.{int(match[2])}" if match else None


def _read_records(stream: BinaryIO, stats: Counter, limit: int) -> Iterator[tuple[int, dict[str, bytes], bytes]]:
    """The records from the stream's position on; one whose data is over ``limit`` bytes is stepped over."""
    start = stream.tell()
    end = stream.seek(0, io.SEEK_END)
    stream.seek(start)
    while True:
        head = stream.read(4)
        if not head:
            return
        try:
            header = _header_fields(_read_exactly(stream, _uint32(head), end))
            op = header["op"][0]
            length = _uint32(_read_exactly(stream, 4, end))
            if op == Ros1Records.OP_INDEX_DATA and _uint32(header.get("ver", b"\0\0\0\0")) == 1:
                entries = 12 * _uint32(header["count"])  # time (8 bytes) + offset (4) per message
                if entries != length:
                    stats["damaged index record"] += 1
                length = entries
            if length > limit and length <= end - stream.tell():
                stream.seek(length, io.SEEK_CUR)
                stats["oversized record"] += 1
                continue
            data = _read_exactly(stream, length, end)
        except (ValueError, KeyError, IndexError, struct.error):
            stats["truncated or damaged record"] += 1
            return
        yield op, header, data


def _read_exactly(stream: BinaryIO, size: int, end: int) -> bytes:
    """``size`` bytes; checked against the stream's ``end`` first, so a damaged length allocates nothing."""
    if size > end - stream.tell():
        raise ValueError("record cut short")
    data = stream.read(size)
    if len(data) != size:
        raise ValueError("record cut short")
    return data


def _header_fields(raw: bytes) -> dict[str, bytes]:
    """A record header: a run of ``uint32 length, name=value`` fields."""
    fields = {}
    pos = 0
    while pos < len(raw):
        (size,) = struct.unpack_from("<I", raw, pos)
        pos += 4
        if pos + size > len(raw):
            raise ValueError("header field runs past the header")
        name, sep, value = raw[pos : pos + size].partition(b"=")
        if not sep:
            raise ValueError("header field without '='")
        fields[name.decode(errors="replace")] = value
        pos += size
    return fields


def _uint32(raw: bytes) -> int:
    return struct.unpack_from("<I", raw)[0]


def _time_ns(raw: bytes) -> int:
    sec, nsec = struct.unpack_from("<II", raw)
    return sec * 10**9 + nsec


def _topic(raw: bytes) -> str:
    name = raw.decode(errors="replace")
    return name if name.startswith("/") else "/" + name


def _typestore_from_definitions(definitions: dict[str, str]):
    """ROS 1 Noetic's typestore plus the bag's definitions of types it lacks (``tf/tfMessage`` ...)."""
    typestore = get_typestore(Stores.ROS1_NOETIC)
    for msgtype, definition in definitions.items():
        if msgtype in typestore.types:
            continue
        try:
            typestore.register(get_types_from_msg(definition, msgtype))
        except TypesysError:
            pass  # unregistered types make their messages count as undecodable
    return typestore
