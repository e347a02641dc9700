"""Camera mode ``fake``: detections read as text lines from a serial link (the fake camera of ``hardware.fakes``).

A robot on fake devices has no OAK-D; the fake camera sees the other fake robots
in the fake world and reports, once a frame, what the OAK-D detector would:
``RED SEEN RANGE BEARING CONFIDENCE\\n`` (red pixels, 0 or 1, metres, radians
counter-clockwise, 0..1; ``-`` for the last three without a sighting).
``CameraLink`` has the detector's ``open`` / ``poll`` / ``close``, so the
runtime supervises it like the OAK-D. Lines that do not parse are counted and
skipped; the parser keeps at most one line, so no stream grows its buffer.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import serial

from common.types import Sighting
from hardware.byte_stream import ByteStreamParser
from hardware.detection import Detection
from hardware.serial_port import open_port, read_chunk

MAX_LINE = 96


class CameraLinkError(Exception):
    """The fake camera's port cannot be opened or was lost."""


def format_line(red_pixels: int, seen: bool, fix: tuple[float, float, float] | None) -> bytes:
    """One frame's line; ``fix`` is ``(range, bearing, confidence)`` or None."""
    tail = "- - -" if fix is None else f"{fix[0]:.4f} {fix[1]:.5f} {fix[2]:.3f}"
    return f"{red_pixels} {int(seen)} {tail}\n".encode()


def parse_line(line: bytes, stamp: float) -> Detection | None:
    """The detection a line reports, or None when it is not a valid line."""
    parts = line.split()
    try:
        red, seen = int(parts[0]), int(parts[1])
        if len(parts) != 5 or red < 0 or seen not in (0, 1):
            return None
        if parts[2:] == [b"-"] * 3:
            return Detection(stamp, red, bool(seen))
        distance, bearing, confidence = (float(p) for p in parts[2:])
    except (ValueError, IndexError):
        return None
    if not (seen and math.isfinite(distance) and distance > 0 and abs(bearing) <= math.pi and 0 < confidence <= 1):
        return None
    return Detection(stamp, red, True, Sighting(stamp, None, distance, bearing, confidence))


class LineParser(ByteStreamParser[bytes]):
    """Newline-terminated lines; a line longer than ``MAX_LINE`` is dropped whole (``malformed``)."""

    max_pending = MAX_LINE

    def __init__(self) -> None:
        super().__init__()
        self._skipping = False  # inside an overlong line, up to its newline

    def _parse(self) -> list[bytes]:
        lines = []
        while (end := self._buf.find(b"\n")) >= 0:
            if self._skipping or end > MAX_LINE:
                self.malformed += not self._skipping
                self._skipping = False
                self._discard(end + 1)
                continue
            lines.append(bytes(self._buf[:end]))
            del self._buf[: end + 1]
        if len(self._buf) > MAX_LINE:  # no newline in sight: not a line of ours
            self.malformed += not self._skipping
            self._skipping = True
            self._discard(len(self._buf))
        return lines


class CameraLink:
    """The fake camera on ``port``: ``poll()`` returns the detection of the newest line."""

    def __init__(self, port: str, clock: Callable[[], float] = time.monotonic) -> None:
        self.port = port
        self._clock = clock
        self._serial: serial.SerialBase | None = None
        self._closing = threading.Event()
        self._parser = LineParser()
        self.frames = 0
        self.bad_lines = 0
        self.sightings = 0

    def open(self) -> None:
        self.close()
        self._closing.clear()
        self._parser = LineParser()
        self._serial = open_port(self.port, 115200, 0.05, CameraLinkError, "camera")

    def poll(self, timeout_s: float = 0.0) -> Detection | None:
        """Detection of the newest valid line that came within ``timeout_s``, or None."""
        ser = self._serial
        if ser is None:
            raise CameraLinkError("camera link is not open")
        deadline = self._clock() + timeout_s
        newest = None
        while True:
            chunk = read_chunk(ser, self._closing, CameraLinkError, "camera", self.port)
            for line in self._parser.feed(chunk or b""):
                detection = parse_line(line, self._clock())
                self.bad_lines += detection is None
                newest = detection or newest
            if newest is not None or chunk is None or self._clock() >= deadline:
                break
        if newest is not None:
            self.frames += 1
            self.sightings += newest.sighting is not None
        return newest

    def stats(self) -> dict[str, int]:
        bad = self.bad_lines + self._parser.malformed
        return {"frames": self.frames, "bad_lines": bad, "sightings": self.sightings}

    def close(self) -> None:
        self._closing.set()
        ser, self._serial = self._serial, None
        if ser is not None:
            ser.close()
