"""Wire codec: round trips, every refusal reason, and fuzzing (only DecodeError ever)."""

import struct
import zlib

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exchange import (
    DecodeError,
    MapMessage,
    PoseMessage,
    SequenceTracker,
    codec,
    decode,
    encode,
)
from occupancy import FREE, OCCUPIED, UNKNOWN, MapImage


def _image(height=30, width=40, seed=0):
    rng = np.random.default_rng(seed)
    pixels = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], np.uint8), size=(height, width))
    return MapImage(pixels, 0.05, -1.25, 3.5)


def _map_message(seq=0, session=7, source=2, image=None, swarm="swarm"):
    return MapMessage(source, seq, 12.5, image or _image(), swarm_id=swarm, session=session)


def _reason(data, **kwargs):
    with pytest.raises(DecodeError) as info:
        decode(data, **kwargs)
    return info.value.reason


def _png_claiming(width, height):
    """A tiny 8-bit grey PNG whose IHDR claims ``width`` x ``height`` (IDAT holds one row only)."""

    def chunk(kind, body):
        return struct.pack("!I", len(body)) + kind + body + struct.pack("!I", zlib.crc32(kind + body))

    ihdr = struct.pack("!IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 8)) + chunk(b"IEND", b"")


def _with_payload(width, height, payload):
    """An unsigned map message carrying an arbitrary payload, header claiming ``width`` x ``height``."""
    swarm = b"swarm"
    return b"".join(
        [
            codec._PREFIX.pack(codec.MAGIC, codec.VERSION, codec.KIND_MAP, 0, len(swarm)),
            swarm,
            codec._COMMON.pack(2, 7, 0, 1.0),
            codec._MAP.pack(0.05, 0.0, 0.0, width, height, codec.ENCODING_PNG, len(payload)),
            payload,
        ]
    )


# --- round trips ------------------------------------------------------------
@pytest.mark.parametrize("key", [None, "swarm secret", b"\x00\xffbinary"])
def test_map_message_round_trip_is_lossless(key):
    sent = _map_message(seq=41, session=2**64 - 1)
    got = decode(encode(sent, key), key=key)
    assert isinstance(got, MapMessage)
    assert (got.source_id, got.seq, got.stamp, got.swarm_id, got.session) == (2, 41, 12.5, "swarm", 2**64 - 1)
    np.testing.assert_array_equal(got.image.pixels, sent.image.pixels)
    assert (got.image.resolution, got.image.origin_x, got.image.origin_y) == (0.05, -1.25, 3.5)


def test_grey_merged_maps_survive_the_round_trip():
    pixels = np.random.default_rng(5).integers(0, 256, (64, 48), dtype=np.uint8)
    got = decode(encode(_map_message(image=MapImage(pixels, 0.1, 0.0, 0.0))))
    np.testing.assert_array_equal(got.image.pixels, pixels)


def test_pose_message_round_trip():
    sent = PoseMessage(3, 9, 4.25, 1.5, -0.25, -3.0, swarm_id="blue", session=11)
    assert decode(encode(sent, "k"), key="k", swarm_id="blue") == sent


def test_typical_map_compresses_far_below_raw_pgm():
    image = MapImage.blank(0, 0, 20, 20, 0.05)  # 400 x 400 unknown
    image.pixels[100:300, 100:300] = FREE
    image.pixels[100, 100:300] = OCCUPIED
    image.pixels[100:300, 299] = OCCUPIED
    ok, pgm = cv2.imencode(".pgm", image.pixels)
    assert ok
    assert len(encode(_map_message(image=image))) * 10 <= len(pgm)


# --- refusals -----------------------------------------------------------------
def test_wrong_key_is_refused():
    data = encode(_map_message(), "right key")
    assert _reason(data, key="wrong key") == "bad_signature"


def test_signing_must_match_the_receivers_setting():
    assert _reason(encode(_map_message()), key="k") == "unsigned"
    assert _reason(encode(_map_message(), "k")) == "unexpected_signature"


def test_tampered_signed_message_is_refused():
    data = bytearray(encode(_map_message(), "k"))
    data[40] ^= 0x01
    assert _reason(bytes(data), key="k") == "bad_signature"


def test_replayed_and_older_sequence_numbers_are_refused():
    tracker = SequenceTracker()
    first, second = encode(_map_message(seq=5)), encode(_map_message(seq=6))
    decode(first, tracker=tracker)
    assert _reason(first, tracker=tracker) == "replayed"
    decode(second, tracker=tracker)
    assert _reason(first, tracker=tracker) == "replayed"
    assert _reason(second, tracker=tracker) == "replayed"


def test_a_restarted_sender_is_accepted_and_its_earlier_epoch_refused():
    tracker = SequenceTracker()
    old = [encode(_map_message(seq=s, session=100)) for s in range(3)]
    decode(old[0], tracker=tracker)
    decode(old[1], tracker=tracker)
    decode(encode(_map_message(seq=0, session=200)), tracker=tracker)  # restart: seq starts again
    decode(encode(_map_message(seq=1, session=200)), tracker=tracker)
    assert _reason(old[2], tracker=tracker) == "stale_session"


def test_sources_and_kinds_are_tracked_separately():
    tracker = SequenceTracker()
    map_1, map_2 = _map_message(seq=3, source=1), _map_message(seq=3, source=2)
    pose_1 = PoseMessage(1, 3, 0.0, 0.5, -0.5, 1.0, session=7)
    got_1 = decode(encode(map_1), tracker=tracker)
    got_2 = decode(encode(map_2), tracker=tracker)  # same seq, other source: not a replay
    assert decode(encode(pose_1), tracker=tracker) == pose_1  # same source and seq, other kind
    assert (type(got_1), got_1.source_id, got_1.seq) == (MapMessage, 1, 3)
    assert (type(got_2), got_2.source_id, got_2.seq) == (MapMessage, 2, 3)
    np.testing.assert_array_equal(got_2.image.pixels, map_2.image.pixels)
    # ...yet each (source, kind) remembers its own last seq
    assert _reason(encode(map_1), tracker=tracker) == "replayed"
    assert _reason(encode(map_2), tracker=tracker) == "replayed"
    assert _reason(encode(pose_1), tracker=tracker) == "replayed"
    assert decode(encode(_map_message(seq=4, source=1)), tracker=tracker).seq == 4
    assert _reason(encode(map_2), tracker=tracker) == "replayed"  # source 1 moving on changes nothing for 2


def test_refused_messages_do_not_advance_the_tracker():
    tracker = SequenceTracker()
    forged = encode(_map_message(seq=1000), "attacker")
    assert _reason(forged, key="k", tracker=tracker) == "bad_signature"
    corrupt = bytearray(encode(_map_message(seq=999)))
    corrupt[-20:-12] = b"\xff" * 8  # inside the compressed image data: passes the IHDR check, fails to inflate
    assert _reason(bytes(corrupt), tracker=tracker) == "corrupt_png"
    sent = _map_message(seq=1)
    got = decode(encode(sent), tracker=tracker)  # seq 1 is still new: neither 1000 nor 999 was recorded
    assert (got.source_id, got.seq, got.session) == (2, 1, 7)
    np.testing.assert_array_equal(got.image.pixels, sent.image.pixels)
    assert _reason(encode(sent), tracker=tracker) == "replayed"  # and the accepted one was


def test_foreign_swarm_is_refused():
    assert _reason(encode(_map_message(swarm="red")), swarm_id="blue") == "foreign_swarm"


def test_every_truncation_is_refused():
    data = encode(_map_message(image=_image(4, 5)))
    for cut in range(len(data)):
        with pytest.raises(DecodeError):
            decode(data[:cut])
    assert _reason(data + b"\x00") == "length_mismatch"


@pytest.mark.parametrize(
    ("offset", "value", "reason"),
    [(0, b"X", "bad_magic"), (4, b"\x09", "unsupported_version"), (5, b"\x07", "unknown_kind"), (6, b"\x80", "bad_flags")],
)
def test_bad_prefix_fields_are_refused(offset, value, reason):
    data = bytearray(encode(_map_message()))
    data[offset : offset + 1] = value
    assert _reason(bytes(data)) == reason


def test_non_finite_or_empty_geometry_is_refused():
    assert _reason(_with_payload(0, 5, _png_claiming(0, 5))) == "bad_header"
    nan_resolution = bytearray(_with_payload(4, 4, _png_claiming(4, 4)))
    offset = codec._PREFIX.size + 5 + codec._COMMON.size
    nan_resolution[offset : offset + 8] = struct.pack("!d", float("nan"))
    assert _reason(bytes(nan_resolution)) == "bad_header"


def test_huge_png_is_refused_before_decompression(monkeypatch):
    def imdecode_must_not_run(*args):
        raise AssertionError("cv2.imdecode was called")

    monkeypatch.setattr(codec.cv2, "imdecode", imdecode_must_not_run)
    bomb = _png_claiming(100_000, 100_000)
    assert len(bomb) < 100
    assert _reason(_with_payload(100_000, 100_000, bomb)) == "too_large"
    # a header that lies about the size is caught by the PNG's own IHDR
    assert _reason(_with_payload(40, 30, bomb)) == "size_mismatch"
    assert _reason(_with_payload(40, 30, bomb), max_pixels=10**12) == "size_mismatch"


def test_pixel_limit_is_configurable():
    data = encode(_map_message(image=_image(30, 40)))
    assert _reason(data, max_pixels=30 * 40 - 1) == "too_large"
    assert decode(data, max_pixels=30 * 40).image.pixels.shape == (30, 40)


def test_png_that_is_not_8_bit_grey_is_refused():
    ok, png16 = cv2.imencode(".png", np.zeros((4, 4), np.uint16))
    assert _reason(_with_payload(4, 4, png16.tobytes())) == "bad_png_format"
    ok, png_rgb = cv2.imencode(".png", np.zeros((4, 4, 3), np.uint8))
    assert _reason(_with_payload(4, 4, png_rgb.tobytes())) == "bad_png_format"


def test_corrupt_png_is_refused():
    assert _reason(_with_payload(4, 4, b"not a png at all, just some bytes")) == "corrupt_png"
    assert _reason(_with_payload(4, 4, _png_claiming(4, 4))) == "corrupt_png"  # IDAT too short


def test_non_bytes_input_is_refused():
    assert _reason("GSWM") == "not_bytes"


# --- fuzzing ------------------------------------------------------------------
FUZZ_MAX_PIXELS = 64 * 64
_VALID = [
    encode(_map_message(image=_image(8, 8, seed=1))),
    encode(PoseMessage(1, 2, 3.0, 0.5, 0.5, 0.1)),
    _with_payload(8, 8, cv2.imencode(".png", np.full((8, 8), FREE, np.uint8))[1].tobytes()),
]


def decode_or_decode_error(data: bytes) -> None:
    """The fuzz property: a message or a ``DecodeError``, nothing else."""
    try:
        message = decode(data, max_pixels=FUZZ_MAX_PIXELS, tracker=SequenceTracker())
    except DecodeError:
        return
    if isinstance(message, MapMessage):
        assert message.image.pixels.size <= FUZZ_MAX_PIXELS


@st.composite
def mutated_messages(draw):
    data = bytearray(draw(st.sampled_from(_VALID)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "cut", "insert"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and data:
            data[i] = draw(st.integers(0, 255))
        elif op == "cut":
            del data[i : i + draw(st.integers(1, 16))]
        else:
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
    return bytes(data)


@st.composite
def well_formed_frames(draw):
    """Consistent framing with arbitrary field values and payloads, to reach the checks behind it."""
    u32, u64 = st.integers(0, 2**32 - 1), st.integers(0, 2**64 - 1)
    kind = draw(st.sampled_from([codec.KIND_MAP, codec.KIND_POSE]))
    swarm = draw(st.one_of(st.just(b"swarm"), st.text(max_size=8).map(str.encode), st.binary(max_size=8)))
    parts = [
        codec._PREFIX.pack(codec.MAGIC, codec.VERSION, kind, 0, len(swarm)),
        swarm,
        codec._COMMON.pack(draw(u32), draw(u64), draw(u64), draw(st.one_of(st.just(1.0), st.floats()))),
    ]
    if kind == codec.KIND_POSE:
        parts.append(codec._POSE.pack(draw(st.floats()), draw(st.floats()), draw(st.floats())))
        return b"".join(parts)
    width, height = draw(st.one_of(st.tuples(st.integers(0, 12), st.integers(0, 12)), st.tuples(u32, u32)))
    if 0 < width * height <= 144 and draw(st.booleans()):
        pixels = np.frombuffer(draw(st.binary(min_size=width * height, max_size=width * height)), np.uint8)
        payload = cv2.imencode(".png", pixels.reshape(height, width))[1].tobytes()
        payload = payload[: draw(st.integers(0, len(payload)))] if draw(st.booleans()) else payload
    else:
        payload = draw(
            st.one_of(st.binary(max_size=64), st.just(_png_claiming(width, height)), st.builds(_png_claiming, u32, u32))
        )
    geometry = draw(st.one_of(st.just([0.05, 0.0, 0.0]), st.lists(st.floats(), min_size=3, max_size=3)))
    parts.append(codec._MAP.pack(*geometry, width, height, draw(st.integers(0, 2)), len(payload)))
    parts.append(payload)
    return b"".join(parts)


FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.binary(max_size=512))
def test_fuzz_arbitrary_bytes(data):
    decode_or_decode_error(data)


@FUZZ
@given(well_formed_frames())
def test_fuzz_well_formed_frames(data):
    decode_or_decode_error(data)


@FUZZ
@given(mutated_messages())
def test_fuzz_mutated_valid_messages(data):
    decode_or_decode_error(data)
