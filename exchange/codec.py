"""The wire format: a versioned binary header plus the map as lossless PNG.

Layout (network byte order)::

    magic "GSWM" | version u8 | kind u8 (1 map, 2 pose) | flags u8 (bit 0: HMAC, bit 1: Ed25519)
    | swarm id length u8 | swarm id utf-8
    | source id u32 | epoch u64 | seq u64 | stamp f64
    map:  resolution f64 | origin x f64 | origin y f64 | width u32 | height u32
          | encoding u8 (1 = PNG) | payload length u32 | payload
    pose: x f64 | y f64 | theta f64
    [signature over everything before it: HMAC-SHA256 32 bytes, or Ed25519 64 bytes]

``decode`` checks cheap things first and never decompresses before the header,
the sender's id (against the key expression it arrived on and the receiver's
list), the signature, the pixel limit, the PNG's chunk structure and the
sequence number have passed. Inflation is bounded by the size the header
declares: a payload that inflates to more is refused after at most that many
bytes, so a forged, replayed, oversized or zip-bomb message costs almost nothing.

Freshness (``exchange.freshness``): the header's epoch grows across a sender's
restarts (a persisted high-water mark, never below the wall clock in µs) and
``seq`` counts up within it; a receiver accepts a sender's message only if its
``(epoch, seq)`` is above the last one it accepted. A recording therefore always
sorts below its sender's live traffic: replayed, it is refused, and it can
never retire the live session, whatever the receiver heard before. Signatures
(``exchange.signing``) make the epoch and seq unforgeable; without them the
network is trusted.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable

import cv2
import numpy as np

from exchange.footprint import Footprint
from exchange.freshness import SequenceTracker
from exchange.messages import DecodeError, MapMessage, Message, PoseMessage
from exchange.signing import FLAG_ED25519, FLAG_HMAC, Signing, signing_from
from occupancy import MapImage

MAGIC = b"GSWM"
VERSION = 1
KIND_MAP = 1
KIND_POSE = 2
ENCODING_PNG = 1
DEFAULT_MAX_PIXELS = 4096 * 4096
#: zlib level for the PNG payload; maps are mostly flat, so a low level already compresses well.
PNG_COMPRESSION = 3

_PREFIX = struct.Struct("!4sBBBB")  # magic, version, kind, flags, swarm id length
_COMMON = struct.Struct("!IQQd")  # source id, epoch, seq, stamp
_MAP = struct.Struct("!dddIIBI")  # resolution, origin x, origin y, width, height, encoding, payload length
_POSE = struct.Struct("!ddd")  # x, y, theta
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IHDR = struct.Struct("!I4sIIBBBBB")  # length, "IHDR", width, height, depth, colour, compression, filter, interlace
_PNG_GREY = 0
_PNG_CHUNK = struct.Struct("!I4s")  # length, type


def encode(message: Message, key: bytes | str | Signing | None = None) -> bytes:
    """Serialise a message; sign it with the scheme given (an HMAC key or a ``Signing``)."""
    swarm = message.swarm_id.encode("utf-8")
    if len(swarm) > 255:
        raise ValueError("swarm id longer than 255 bytes")
    if not 0 <= message.source_id <= 0xFFFFFFFF:
        raise ValueError(f"source id {message.source_id} out of range")
    signing = signing_from(key)
    kind = KIND_MAP if isinstance(message, MapMessage) else KIND_POSE
    parts = [
        _PREFIX.pack(MAGIC, VERSION, kind, signing.flag if signing else 0, len(swarm)),
        swarm,
        _COMMON.pack(message.source_id, message.session, message.seq, message.stamp),
    ]
    if isinstance(message, MapMessage):
        image = message.image
        ok, png = cv2.imencode(".png", image.pixels, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
        if not ok:
            raise ValueError("OpenCV could not encode the map as PNG")
        payload = png.tobytes()
        parts.append(
            _MAP.pack(
                image.resolution, image.origin_x, image.origin_y, image.width, image.height, ENCODING_PNG, len(payload)
            )
        )
        parts.append(payload)
    else:
        parts.append(_POSE.pack(message.x, message.y, message.theta))
    body = b"".join(parts)
    return body + signing.sign(body) if signing else body


def decode(
    data: bytes,
    *,
    key: bytes | str | Signing | None = None,
    max_pixels: int = DEFAULT_MAX_PIXELS,
    swarm_id: str | None = None,
    tracker: SequenceTracker | None = None,
    sender: str | None = None,
    admit: Callable[[int], str | None] | None = None,
    admit_geometry: Callable[[Footprint], str | None] | None = None,
) -> Message:
    """Parse and validate one message; raise ``DecodeError`` for anything wrong.

    With ``key`` (an HMAC key or a ``Signing``), only messages signed in that
    scheme pass; without, signed messages are refused too (a swarm is either
    signed or not). ``swarm_id`` refuses other swarms' messages; ``sender`` is
    the robot id of the key expression the message arrived on, which must be
    the header's source id; ``admit(source_id)`` returns a reason to refuse a
    source before any state about it exists, ``admit_geometry(footprint)`` says
    why a map's declared placement is ``bad_geometry`` before it is decompressed;
    ``tracker`` refuses replays and records every message that passes.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError("not_bytes", type(data).__name__)
    data = bytes(data)
    if len(data) < _PREFIX.size:
        raise DecodeError("truncated", f"{len(data)} bytes")
    magic, version, kind, flags, swarm_len = _PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise DecodeError("bad_magic", repr(magic))
    if version != VERSION:
        raise DecodeError("unsupported_version", str(version))
    if kind not in (KIND_MAP, KIND_POSE):
        raise DecodeError("unknown_kind", str(kind))
    if flags not in (0, FLAG_HMAC, FLAG_ED25519):
        raise DecodeError("bad_flags", f"{flags:#x}")
    offset = _PREFIX.size + swarm_len
    body_struct = _MAP if kind == KIND_MAP else _POSE
    if len(data) < offset + _COMMON.size + body_struct.size:
        raise DecodeError("truncated", f"{len(data)} bytes, header needs {offset + _COMMON.size + body_struct.size}")
    try:
        sender_swarm = data[_PREFIX.size : offset].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DecodeError("bad_swarm_id", str(exc)) from exc
    source_id, epoch, seq, stamp = _COMMON.unpack_from(data, offset)
    offset += _COMMON.size
    fields = body_struct.unpack_from(data, offset)
    offset += body_struct.size
    payload_len = fields[-1] if kind == KIND_MAP else 0
    tag_size = {0: 0, FLAG_HMAC: 32, FLAG_ED25519: 64}[flags]
    expected = offset + payload_len + tag_size
    if len(data) != expected:
        raise DecodeError("length_mismatch", f"{len(data)} bytes, header says {expected}")
    if swarm_id is not None and sender_swarm != swarm_id:
        raise DecodeError("foreign_swarm", repr(sender_swarm))
    if sender is not None and sender != str(source_id):
        raise DecodeError("source_mismatch", f"header says source {source_id}, key expression says {sender!r}")
    refusal = admit(source_id) if admit is not None else None
    if refusal:
        raise DecodeError(refusal, f"source {source_id}", source_id, stamp)
    _verify(signing_from(key), flags, source_id, data, tag_size)
    if not math.isfinite(stamp):
        raise DecodeError("bad_header", f"stamp {stamp}")

    if kind == KIND_POSE:
        if not all(math.isfinite(v) for v in fields):
            raise DecodeError("bad_header", f"pose {fields}")
        if tracker is not None:
            tracker.record(source_id, kind, epoch, seq)
        return PoseMessage(source_id, seq, stamp, *fields, swarm_id=sender_swarm, session=epoch)

    resolution, origin_x, origin_y, width, height, encoding, _ = fields
    if not (math.isfinite(resolution) and resolution > 0 and math.isfinite(origin_x) and math.isfinite(origin_y)):
        raise DecodeError("bad_header", f"resolution {resolution}, origin ({origin_x}, {origin_y})")
    if width == 0 or height == 0:
        raise DecodeError("bad_header", f"empty image {width}x{height}")
    if width * height > max_pixels:
        raise DecodeError("too_large", f"{width}x{height} exceeds {max_pixels} pixels")
    if encoding != ENCODING_PNG:
        raise DecodeError("unknown_encoding", str(encoding))
    footprint = Footprint.declared(resolution, origin_x, origin_y, width, height)
    refusal = admit_geometry(footprint) if admit_geometry is not None else None
    if refusal:
        raise DecodeError("bad_geometry", refusal, source_id, stamp)
    payload = memoryview(data)[offset : offset + payload_len]  # views, not copies, of a message of any size
    image_data = _check_png_chunks(payload, width, height)
    if tracker is not None:
        tracker.check(source_id, kind, epoch, seq)
    _check_inflated_size(image_data, height * (width + 1))
    pixels = _decode_png(payload, width, height)
    if tracker is not None:
        tracker.record(source_id, kind, epoch, seq)
    image = MapImage(pixels, resolution, origin_x, origin_y)
    return MapMessage(source_id, seq, stamp, image, swarm_id=sender_swarm, session=epoch)


def _verify(signing: Signing | None, flags: int, source_id: int, data: bytes, tag_size: int) -> None:
    if signing is None:
        if flags:
            raise DecodeError("unexpected_signature", "signed message but no key configured")
        return
    if not flags:
        raise DecodeError("unsigned", "this swarm requires signed messages")
    if flags != signing.flag:
        raise DecodeError("wrong_scheme", f"flags {flags:#x}, this swarm signs with {signing.flag:#x}")
    signing.verify(source_id, data[:-tag_size], data[-tag_size:])


def _check_png_chunks(payload: memoryview, width: int, height: int) -> list[memoryview]:
    """Refuse a PNG whose IHDR disagrees with the header or that holds more than IHDR, IDAT and IEND.

    Returns the zlib stream (the IDAT chunks' data, in order). No decompression:
    ancillary chunks (some of them compressed) are refused, not skipped.
    """
    start = len(_PNG_SIGNATURE)
    if len(payload) < start + _PNG_IHDR.size + 4 or payload[:start] != _PNG_SIGNATURE:
        raise DecodeError("corrupt_png", "no PNG signature and IHDR chunk")
    length, chunk, png_w, png_h, depth, colour, *_ = _PNG_IHDR.unpack_from(payload, start)
    ihdr_end = start + _PNG_IHDR.size
    crc = struct.unpack_from("!I", payload, ihdr_end)[0]
    if length != 13 or chunk != b"IHDR" or zlib.crc32(payload[start + 4 : ihdr_end]) != crc:
        raise DecodeError("corrupt_png", "bad IHDR chunk")
    if (png_w, png_h) != (width, height):
        raise DecodeError("size_mismatch", f"PNG is {png_w}x{png_h}, header says {width}x{height}")
    if (depth, colour) != (8, _PNG_GREY):
        raise DecodeError("bad_png_format", f"bit depth {depth}, colour type {colour}; need 8-bit grey")
    if payload[ihdr_end - 1] != 0:
        raise DecodeError("bad_png_format", "interlaced PNG")
    offset, idat = ihdr_end + 4, []
    while offset + _PNG_CHUNK.size <= len(payload):
        length, chunk = _PNG_CHUNK.unpack_from(payload, offset)
        body = offset + _PNG_CHUNK.size
        if chunk == b"IEND":
            return idat
        if chunk != b"IDAT":
            raise DecodeError("bad_png_format", f"chunk {chunk!r}; only IHDR, IDAT and IEND are accepted")
        idat.append(payload[body : body + length])
        offset = body + length + 4
    raise DecodeError("corrupt_png", "no IEND chunk")


def _check_inflated_size(stream: list[memoryview], size: int) -> None:
    """Inflate at most ``size + 1`` bytes: the image data must be exactly ``size`` bytes and end there."""
    inflater, inflated = zlib.decompressobj(), 0
    try:
        for piece in stream:
            inflated += len(inflater.decompress(piece, size + 1 - inflated))
            if inflated > size or inflater.unconsumed_tail:
                break
    except zlib.error as exc:
        raise DecodeError("corrupt_png", f"zlib: {exc}") from None
    if inflated > size or inflater.unconsumed_tail:
        raise DecodeError("inflate_limit", f"image data inflates beyond the {size} bytes the header declares")
    if inflated < size or not inflater.eof:
        raise DecodeError("corrupt_png", f"image data inflates to {inflated} of {size} bytes")


def _decode_png(payload: memoryview, width: int, height: int) -> np.ndarray:
    try:
        pixels = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise DecodeError("corrupt_png", str(exc).strip()) from exc
    if pixels is None:
        raise DecodeError("corrupt_png", "OpenCV could not decode the payload")
    if pixels.dtype != np.uint8 or pixels.shape != (height, width):
        raise DecodeError("size_mismatch", f"decoded {pixels.dtype} {pixels.shape}, header says {width}x{height}")
    return pixels
