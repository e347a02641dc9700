"""Packets out of a serial byte stream: the buffer and the counters the drivers' parsers share.

A subclass finds its packets at the front of ``_buf`` (``_parse``) and drops
what cannot start one (``_discard``). Its invariant, which the hostile-serial
tests check: between feeds it keeps at most ``max_pending`` bytes, one packet
short of complete, so no byte stream can make the buffer grow; and what it
returns and counts does not depend on how the stream was split into feeds.
"""

from __future__ import annotations

from typing import Generic, TypeVar

PacketT = TypeVar("PacketT")


class ByteStreamParser(Generic[PacketT]):
    """Feeds bytes in, packets out; never raises, counts what it drops."""

    max_pending: int
    """Most bytes kept between feeds (the longest packet, minus one byte)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.packets = 0
        self.bad_checksums = 0
        self.malformed = 0
        self.discarded_bytes = 0

    @property
    def pending(self) -> int:
        """Bytes held for a packet not yet complete."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[PacketT]:
        """The packets completed by ``data``."""
        self._buf += data
        out = self._parse()
        self.packets += len(out)
        return out

    def _parse(self) -> list[PacketT]:
        raise NotImplementedError

    def _discard(self, n: int) -> None:
        if n:
            self.discarded_bytes += n
            del self._buf[:n]
