"""Hostile serial streams (issue 10, finding 10): bounded buffers, and results that do not depend
on how the UART splits the stream into reads."""

from __future__ import annotations

import tracemalloc

from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.rvr import MAX_FRAME_BYTES, RvrPacketParser
from hardware.ydlidar import RevolutionAssembler, ScanPacketParser, X4Config
from hardware.ydlidar.device import MAX_REVOLUTION_SAMPLES
from tests.hostile import serial_attacks as attacks


def test_x4_revolution_without_a_next_start_packet_is_dropped_within_a_fixed_size():
    parser, assembler = ScanPacketParser(), RevolutionAssembler(X4Config())
    stream = attacks.x4_lost_start(5001 * 90)  # the issue measured 83 MiB held per 20 000 packets
    tracemalloc.start()
    most = 0
    for at in range(0, len(stream), 4096):
        for packet in parser.feed(stream[at : at + 4096]):
            assert assembler.add(packet, 0.0) is None
        most = max(most, assembler.pending_samples)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert parser.packets == 5001
    assert most <= MAX_REVOLUTION_SAMPLES
    assert assembler.overlong_revolutions == 1  # dropped once, then every packet is an orphan
    assert assembler.orphan_packets == 5000 - MAX_REVOLUTION_SAMPLES // attacks.X4_SAMPLES
    assert peak < 1 << 20
    # The next start packets make revolutions again.
    after = [attacks.x4_packet(k, start=k % 2 == 0) for k in range(4)]
    scans = [assembler.add(p, 1.0) for p in parser.feed(b"".join(after))]
    assert [s is not None for s in scans] == [False, False, True, False] and assembler.revolutions == 1


def test_x4_parser_keeps_less_than_one_packet_between_reads():
    for stream in (attacks.x4_false_headers(50_000), attacks.x4_sync_flood(50_000), attacks.x4_lost_start(50_000)):
        parser = ScanPacketParser()
        _, pending = attacks.feed(parser, stream, [1, 7, 64, 600, 4096] * 40)
        assert pending <= ScanPacketParser.max_pending


def test_rvr_frame_over_the_cap_is_dropped_whole_or_split():
    stream = attacks.rvr_long_frames(3000)
    whole = RvrPacketParser()
    packets = whole.feed(stream)
    assert [p.sequence for p in packets] == list(range(6))  # the short frames, never the long ones
    assert whole.malformed == 6 and whole.pending == 0
    for read in (1, 2, 100, 511, 512, 513, 514):
        split = RvrPacketParser()
        assert attacks.feed(split, stream, [read] * len(stream))[0] == packets
        assert attacks.counts(split) == attacks.counts(whole)


def test_rvr_parser_without_eop_keeps_at_most_one_frame():
    parser = RvrPacketParser()
    _, pending = attacks.feed(parser, attacks.rvr_unterminated(100_000), [4096] * 30)
    assert pending <= RvrPacketParser.max_pending == MAX_FRAME_BYTES + 1
    assert parser.malformed == 1 and parser.packets == 0


# Streams of the pieces that matter: valid frames short and over the cap, frame bytes, garbage.
rvr_pieces = st.one_of(
    st.builds(attacks.rvr_frame, st.integers(0, 255), st.integers(0, MAX_FRAME_BYTES // 2 + 4)),
    st.sampled_from([b"\x8d", b"\xd8", b"\xab", b"\xab\x05"]),
    st.binary(max_size=40),
)
x4_pieces = st.one_of(
    st.builds(attacks.x4_packet, st.integers(0, 1000), st.booleans(), st.integers(1, 255)),
    st.sampled_from([b"\xaa", b"\x55", b"\xaa\x55", b"\xaa\x55\x01\x05\x01\x00\x01\x00"]),
    st.binary(max_size=40),
)
reads = st.lists(st.integers(1, 700), min_size=1, max_size=30)


@settings(max_examples=150, deadline=None)
@given(pieces=st.lists(rvr_pieces, max_size=25), sizes=reads)
def test_rvr_result_does_not_depend_on_the_chunking(pieces, sizes):
    stream = b"".join(pieces)
    whole = RvrPacketParser()
    expected = whole.feed(stream)
    split = RvrPacketParser()
    packets, pending = attacks.feed(split, stream, sizes * (len(stream) // len(sizes) + 1))
    assert packets == expected and attacks.counts(split) == attacks.counts(whole)
    assert pending <= RvrPacketParser.max_pending


def _x4_key(packets) -> list:
    return [(p.start, p.frequency_hz, p.angles_deg.tolist(), p.distances_mm.tolist()) for p in packets]


@settings(max_examples=150, deadline=None)
@given(pieces=st.lists(x4_pieces, max_size=25), sizes=reads)
def test_x4_result_does_not_depend_on_the_chunking(pieces, sizes):
    stream = b"".join(pieces)
    whole = ScanPacketParser()
    expected = _x4_key(whole.feed(stream))
    split = ScanPacketParser()
    packets, pending = attacks.feed(split, stream, sizes * (len(stream) // len(sizes) + 1))
    assert _x4_key(packets) == expected and attacks.counts(split) == attacks.counts(whole)
    assert pending <= ScanPacketParser.max_pending
