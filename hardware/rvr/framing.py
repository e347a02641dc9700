"""RVR packet framing: the packet, its checksum and escaping, and packets out of a byte stream.

Packet: SOP ``8D``, flags, [target id], [source id], device id, command id,
sequence number, [error code, responses only], payload, checksum, EOP ``D8``.
Checksum = ``~sum(bytes between SOP and checksum) & 0xFF`` on unescaped bytes;
``8D``, ``D8`` and ``AB`` inside a packet are sent as ``AB 05``, ``AB 50``, ``AB 23``.
Payloads are big-endian.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag

from hardware.byte_stream import ByteStreamParser

SOP = 0x8D
EOP = 0xD8
ESC = 0xAB
_ESCAPED = {SOP: 0x05, EOP: 0x50, ESC: 0x23}
_UNESCAPED = {v: k for k, v in _ESCAPED.items()}
MAX_FRAME_BYTES = 512  # escaped bytes between SOP and EOP; longer means a lost EOP
_WINDOW = MAX_FRAME_BYTES + 2  # SOP, the longest frame, EOP: how far a parser ever looks


class Flag(IntFlag):
    IS_RESPONSE = 0x01
    REQUESTS_RESPONSE = 0x02
    REQUESTS_ERROR_RESPONSE = 0x04
    IS_ACTIVITY = 0x08
    HAS_TARGET = 0x10
    HAS_SOURCE = 0x20
    EXTENDED_FLAGS = 0x80


class RvrError(Exception):
    """The RVR, its link or its byte stream is unusable."""


class RvrChecksumError(RvrError):
    """A frame whose checksum does not match its bytes."""


_FIELD_FLAGS = int(Flag.HAS_TARGET | Flag.HAS_SOURCE | Flag.IS_RESPONSE)


@dataclass(frozen=True, slots=True)
class RvrPacket:
    """One packet. ``flags`` holds the request and activity bits; the target, source and
    response bits follow from ``target``, ``source`` and ``error`` (set on responses only)."""

    device: int
    command: int
    sequence: int
    payload: bytes = b""
    flags: int = 0
    target: int | None = None
    source: int | None = None
    error: int | None = None

    @property
    def is_response(self) -> bool:
        return self.error is not None

    def encode(self) -> bytes:
        """The framed, escaped bytes on the wire."""
        flags = self.flags & ~_FIELD_FLAGS & 0xFF
        body = bytearray([0])
        if self.target is not None:
            flags |= Flag.HAS_TARGET
            body.append(self.target)
        if self.source is not None:
            flags |= Flag.HAS_SOURCE
            body.append(self.source)
        body += bytes([self.device, self.command, self.sequence])
        if self.error is not None:
            flags |= Flag.IS_RESPONSE
            body.append(self.error)
        body[0] = flags
        body += self.payload
        body.append(checksum(body))
        return bytes([SOP]) + escape(body) + bytes([EOP])


def checksum(body: bytes) -> int:
    return ~sum(body) & 0xFF


def escape(body: bytes) -> bytes:
    out = bytearray()
    for b in body:
        if b in _ESCAPED:
            out += bytes([ESC, _ESCAPED[b]])
        else:
            out.append(b)
    return bytes(out)


def unescape(data: bytes) -> bytes:
    out = bytearray()
    it = iter(data)
    for b in it:
        if b == ESC:
            code = next(it, None)
            if code not in _UNESCAPED:
                raise RvrError(f"bad escape sequence AB {code if code is None else hex(code)}")
            out.append(_UNESCAPED[code])
        else:
            out.append(b)
    return bytes(out)


def decode_frame(frame: bytes) -> RvrPacket:
    """Decode the escaped bytes between SOP and EOP; raises ``RvrError``."""
    body = unescape(frame)
    if len(body) < 5:
        raise RvrError(f"frame too short ({len(body)} bytes)")
    if checksum(body[:-1]) != body[-1]:
        raise RvrChecksumError(f"bad checksum {body[-1]:#04x}")
    flags, i = body[0], 1
    if flags & Flag.EXTENDED_FLAGS:
        raise RvrError("extended flags are not supported")
    target = source = error = None
    if flags & Flag.HAS_TARGET:
        target, i = body[i], i + 1
    if flags & Flag.HAS_SOURCE:
        source, i = body[i], i + 1
    header = 4 if flags & Flag.IS_RESPONSE else 3
    if len(body) - 1 < i + header:
        raise RvrError("frame shorter than its header")
    device, command, sequence = body[i : i + 3]
    if flags & Flag.IS_RESPONSE:
        error = body[i + 3]
    payload = bytes(body[i + header : -1])
    return RvrPacket(device, command, sequence, payload, flags & ~_FIELD_FLAGS, target, source, error)


class RvrPacketParser(ByteStreamParser[RvrPacket]):
    """Packets out of an arbitrary byte stream.

    SOP and EOP never occur inside an escaped frame, so a new SOP always restarts
    the search and garbage can swallow at most the frame it interrupts. A frame
    over ``MAX_FRAME_BYTES`` is dropped as soon as its first ``MAX_FRAME_BYTES + 1``
    bytes have come, whether its EOP comes in the same read or never.
    """

    max_pending = MAX_FRAME_BYTES + 1  # SOP and the longest frame, no EOP yet

    def _parse(self) -> list[RvrPacket]:
        buf = self._buf
        out: list[RvrPacket] = []
        while True:
            start = buf.find(SOP)
            if start < 0:
                self._discard(len(buf))
                return out
            self._discard(start)
            end = buf.find(EOP, 1, _WINDOW)
            restart = buf.find(SOP, 1, _WINDOW)
            if 0 < restart and (end < 0 or restart < end):
                self.malformed += 1  # frame cut short by a new SOP
                self._discard(restart)
                continue
            if end < 0:
                if len(buf) < _WINDOW:
                    return out  # not complete yet, and not too long yet
                self.malformed += 1  # too long: a lost EOP, or not a frame at all
                self._discard(_WINDOW)
                continue
            frame = bytes(buf[1:end])
            del buf[: end + 1]
            try:
                out.append(decode_frame(frame))
            except RvrChecksumError:
                self.bad_checksums += 1
                self.discarded_bytes += len(frame) + 2
            except RvrError:
                self.malformed += 1
                self.discarded_bytes += len(frame) + 2
