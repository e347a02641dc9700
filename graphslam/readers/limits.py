"""How much of a log one record may cost: the longest text line, the largest (inflated) bag chunk.

A hostile or broken log must not decide how much memory a reader takes: a
gzip log can hold one line of gigabytes, and a bag chunk of a kilobyte can
inflate to gigabytes. Readers read lines with a length limit and inflate
chunks incrementally up to a cap; what is over the cap is skipped and counted.
"""

from __future__ import annotations

import bz2
from collections.abc import Iterator
from typing import IO

import lz4.frame

MAX_LINE_BYTES = 1 << 20
"""A CARMEN line is a few kB (ROBOTLASER1 with 1081 beams and remissions: ~20 kB)."""
MAX_CHUNK_BYTES = 64 << 20
"""ROS 1 chunks are 768 kB by default; a chunk is larger only around one larger message."""
_PIECE = 1 << 20


class OverCap(ValueError):
    """An input larger than its configured cap; skipped and counted by the reader."""


def bounded_lines(stream: IO[str], limit: int) -> Iterator[str | None]:
    """The stream's lines; ``None`` for a line longer than ``limit``, whose rest is skipped in pieces."""
    while True:
        line = stream.readline(limit + 1)
        if not line:
            return
        if len(line) <= limit or line.endswith("\n"):
            yield line
            continue
        while (rest := stream.readline(limit)) and not rest.endswith("\n"):
            pass
        yield None


def inflate(compression: str, data: bytes, limit: int) -> bytes:
    """A bag chunk's content; ``OverCap`` past ``limit`` bytes, ``EOFError`` when the stream is cut."""
    if compression == "none":
        if len(data) > limit:
            raise OverCap(f"chunk of {len(data)} bytes")
        return data
    if compression == "bz2":
        decompressor = bz2.BZ2Decompressor()
    elif compression == "lz4":
        decompressor = lz4.frame.LZ4FrameDecompressor()
    else:
        raise ValueError(f"unknown chunk compression {compression!r}")
    parts, size = [], 0
    piece = decompressor.decompress(data, max_length=_PIECE)
    while True:  # in pieces: lz4 allocates all of max_length up front
        parts.append(piece)
        size += len(piece)
        if size > limit:
            raise OverCap(f"{compression} chunk inflating past {limit} bytes")
        if decompressor.eof:
            return b"".join(parts)
        if decompressor.needs_input:
            raise EOFError(f"{compression} chunk cut short")
        piece = decompressor.decompress(b"", max_length=_PIECE)
