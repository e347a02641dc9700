"""YDLidar X4 byte protocol: commands, response headers, scan packets and their stream parser.

Written from the YDLidar X4 development manual (protocol facts only); the device
that speaks it over serial is ``hardware.ydlidar.device``:

* 128000 baud, 8N1. Commands are two bytes: ``A5 60`` start scan, ``A5 65`` stop,
  ``A5 90`` device info, ``A5 91`` health.
* A reply starts with ``A5 5A`` and 4 little-endian bytes (low 30 bits: content
  length, high 2 bits: mode, 0 single / 1 continuous), then a type code
  (``04`` device info, ``06`` health, ``81`` scan).
* Scan data is a stream of packets: PH ``AA 55``, CT (bit 0: first packet of a
  revolution, bits 7..1 on that packet: scan frequency x10 Hz), LSN (sample count),
  FSA and LSA (angle = (value >> 1) / 64 degrees, bit 0 a check bit that is always 1),
  CS (XOR of every little-endian 16-bit word of the packet but itself), then LSN
  samples of 2 bytes: distance = Si / 4 mm, 0 = no return.
* Angles: linear between FSA and LSA (clockwise difference, so LSA < FSA wraps),
  plus the second-level correction ``atan(21.8 * (155.3 - d) / (155.3 * d))``
  degrees for d > 0 mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hardware.byte_stream import ByteStreamParser

__all__ = [
    "CMD_START_SCAN",
    "CMD_STOP",
    "CMD_DEVICE_INFO",
    "CMD_HEALTH",
    "RESPONSE_SYNC",
    "RESPONSE_HEADER_BYTES",
    "TYPE_DEVICE_INFO",
    "TYPE_HEALTH",
    "TYPE_SCAN",
    "MODE_SINGLE",
    "MODE_CONTINUOUS",
    "PACKET_SYNC",
    "PACKET_HEADER_BYTES",
    "MAX_DISTANCE_MM",
    "HEALTH_ERROR",
    "YdlidarError",
    "ChecksumError",
    "ResponseHeader",
    "DeviceInfo",
    "Health",
    "ScanPacket",
    "angle_correction_deg",
    "decode_scan_packet",
    "encode_scan_packet",
    "ScanPacketParser",
]

CMD_START_SCAN = b"\xa5\x60"
CMD_STOP = b"\xa5\x65"
CMD_DEVICE_INFO = b"\xa5\x90"
CMD_HEALTH = b"\xa5\x91"

RESPONSE_SYNC = b"\xa5\x5a"
RESPONSE_HEADER_BYTES = 7
TYPE_DEVICE_INFO = 0x04
TYPE_HEALTH = 0x06
TYPE_SCAN = 0x81
MODE_SINGLE = 0
MODE_CONTINUOUS = 1

PACKET_SYNC = b"\xaa\x55"
PACKET_HEADER_BYTES = 10
MAX_PACKET_BYTES = PACKET_HEADER_BYTES + 2 * 255
MAX_DISTANCE_MM = 0xFFFF / 4.0

HEALTH_ERROR = 2


class YdlidarError(Exception):
    """The lidar, its link or its byte stream is unusable."""


class ChecksumError(YdlidarError):
    """A scan packet whose CS word does not match its content."""


@dataclass(frozen=True, slots=True)
class ResponseHeader:
    length: int
    mode: int
    type_code: int

    @staticmethod
    def parse(data: bytes) -> ResponseHeader:
        if len(data) != RESPONSE_HEADER_BYTES or data[:2] != RESPONSE_SYNC:
            raise YdlidarError(f"not a response header: {data.hex(' ')}")
        word = int.from_bytes(data[2:6], "little")
        return ResponseHeader(word & 0x3FFFFFFF, word >> 30, data[6])

    def encode(self) -> bytes:
        word = (self.length & 0x3FFFFFFF) | (self.mode << 30)
        return RESPONSE_SYNC + word.to_bytes(4, "little") + bytes([self.type_code])


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    model: int
    firmware: tuple[int, int]  # (major, minor)
    hardware: int
    serial_number: str

    @staticmethod
    def parse(content: bytes) -> DeviceInfo:
        if len(content) != 20:
            raise YdlidarError(f"device info is 20 bytes, got {len(content)}")
        return DeviceInfo(content[0], (content[1], content[2]), content[3], content[4:].hex())


@dataclass(frozen=True, slots=True)
class Health:
    status: int  # 0 ok, 1 warning, 2 error
    error_code: int

    @staticmethod
    def parse(content: bytes) -> Health:
        if len(content) != 3:
            raise YdlidarError(f"health is 3 bytes, got {len(content)}")
        return Health(content[0], int.from_bytes(content[1:3], "little"))


@dataclass(frozen=True, slots=True, eq=False)
class ScanPacket:
    """One decoded packet; angles are corrected, clockwise in the lidar frame, in [0, 360)."""

    start: bool
    frequency_hz: float | None  # reported on start packets only
    angles_deg: np.ndarray
    distances_mm: np.ndarray


def angle_correction_deg(distances_mm: np.ndarray) -> np.ndarray:
    """Second-level angle correction (degrees); 0 where there is no return."""
    d = np.asarray(distances_mm, dtype=float)
    out = np.zeros_like(d)
    hit = d > 0
    out[hit] = np.degrees(np.arctan(21.8 * (155.3 - d[hit]) / (155.3 * d[hit])))
    return out


def _raw_angle(value: int) -> float:
    return (value >> 1) / 64.0


def _encode_angle(angle_deg: float) -> int:
    return ((round(angle_deg * 64.0) % (360 * 64)) << 1) | 1


def decode_scan_packet(data: bytes) -> ScanPacket:
    """Decode one complete packet (header + samples); raises ``YdlidarError``."""
    if len(data) < PACKET_HEADER_BYTES or data[:2] != PACKET_SYNC:
        raise YdlidarError("packet does not start with AA 55")
    ct, lsn = data[2], data[3]
    if lsn == 0 or len(data) != PACKET_HEADER_BYTES + 2 * lsn:
        raise YdlidarError(f"packet length {len(data)} does not match LSN {lsn}")
    words = np.frombuffer(data, dtype="<u2")
    fsa, lsa, cs = int(words[2]), int(words[3]), int(words[4])
    if not (fsa & 1 and lsa & 1):
        raise YdlidarError("FSA/LSA check bit is not set")
    if int(np.bitwise_xor.reduce(words[:4]) ^ np.bitwise_xor.reduce(words[5:])) != cs:
        raise ChecksumError(f"bad checksum {cs:#06x}")
    distances = words[5:].astype(float) / 4.0
    first, last = _raw_angle(fsa), _raw_angle(lsa)
    if lsn > 1:
        diff = (last - first) % 360.0
        angles = first + diff / (lsn - 1) * np.arange(lsn)
    else:
        angles = np.array([first])
    angles = (angles + angle_correction_deg(distances)) % 360.0
    start = bool(ct & 1)
    return ScanPacket(start, (ct >> 1) / 10.0 if start else None, angles, distances)


def encode_scan_packet(
    start: bool,
    first_angle_deg: float,
    last_angle_deg: float,
    distances_mm: np.ndarray,
    frequency_hz: float = 0.0,
) -> bytes:
    """Build a packet the way the X4 sends it (angles uncorrected, first-level)."""
    samples = np.round(np.asarray(distances_mm, dtype=float) * 4.0)
    samples = np.clip(samples, 0, 0xFFFF).astype("<u2")
    if not 1 <= len(samples) <= 255:
        raise YdlidarError(f"a packet holds 1..255 samples, got {len(samples)}")
    ct = ((round(frequency_hz * 10) & 0x7F) << 1 | 1) if start else 0
    head = np.array(
        [0x55AA, ct | len(samples) << 8, _encode_angle(first_angle_deg), _encode_angle(last_angle_deg)],
        dtype="<u2",
    )
    cs = np.bitwise_xor.reduce(head) ^ np.bitwise_xor.reduce(samples)
    return head.tobytes() + np.array([cs], dtype="<u2").tobytes() + samples.tobytes()


class ScanPacketParser(ByteStreamParser[ScanPacket]):
    """Scan packets out of an arbitrary byte stream.

    Bytes before a sync word are discarded, packets with a bad check bit or checksum
    are counted and skipped, and the search resumes right after their sync word, so
    valid packets overlapped by a false header are still found.
    """

    max_pending = MAX_PACKET_BYTES - 1

    def _parse(self) -> list[ScanPacket]:
        buf = self._buf
        out: list[ScanPacket] = []
        while True:
            i = buf.find(PACKET_SYNC)
            if i < 0:
                keep = 1 if buf.endswith(PACKET_SYNC[:1]) else 0
                self._discard(len(buf) - keep)
                return out
            self._discard(i)
            if len(buf) < PACKET_HEADER_BYTES:
                return out
            lsn = buf[3]
            if lsn == 0 or not (buf[4] & 1 and buf[6] & 1):
                self.malformed += 1
                self._discard(2)
                continue
            size = PACKET_HEADER_BYTES + 2 * lsn
            if len(buf) < size:
                return out
            try:
                out.append(decode_scan_packet(bytes(buf[:size])))
            except ChecksumError:
                self.bad_checksums += 1
                self._discard(2)
                continue
            del buf[:size]
