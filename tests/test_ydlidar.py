"""YDLidar X4: packet decoding, stream resynchronisation, revolutions as REP-103 scans, the driver on a pty."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.types import Pose2
from hardware.fakes import FakeX4, FaultConfig, PtyLink, SegmentWorld
from hardware.ydlidar import (
    ChecksumError,
    DeviceInfo,
    ResponseHeader,
    RevolutionAssembler,
    ScanPacketParser,
    X4Config,
    YdlidarError,
    YdlidarX4,
    angle_correction_deg,
    decode_scan_packet,
    encode_scan_packet,
)


def with_checksum(packet: bytes) -> bytes:
    """Fill CS (bytes 8-9) by XOR of the little-endian words, computed by hand."""
    words = [int.from_bytes(packet[i : i + 2], "little") for i in range(0, len(packet), 2)]
    cs = 0
    for k, w in enumerate(words):
        if k != 4:
            cs ^= w
    return packet[:8] + cs.to_bytes(2, "little") + packet[10:]


def manual_packet(sample: bytes) -> bytes:
    # The development manual's example: bytes 4..8 of the packet are 28 E5 6F BD 79.
    return with_checksum(bytes.fromhex("AA 55 00 28 E5 6F BD 79 00 00") + sample * 0x28)


def test_manual_example_distance_and_first_level_angles():
    packet = decode_scan_packet(manual_packet(bytes.fromhex("E5 6F")))
    assert len(packet.distances_mm) == 40
    assert packet.distances_mm[0] == pytest.approx(7161.25)  # the manual: S = 0x6FE5 -> 7161.25 mm
    correction = angle_correction_deg(np.array([7161.25]))[0]
    assert packet.angles_deg[0] - correction == pytest.approx(223.78, abs=0.01)  # FSA 0x6FE5
    assert packet.angles_deg[-1] - correction == pytest.approx(243.47, abs=0.01)  # LSA 0x79BD
    steps = np.diff(packet.angles_deg)
    assert steps == pytest.approx(np.full(39, (243.46875 - 223.78125) / 39))


def test_manual_example_second_level_correction_at_one_metre():
    one_metre = (4000).to_bytes(2, "little")  # Si = 4 * 1000 mm
    packet = decode_scan_packet(manual_packet(one_metre))
    assert angle_correction_deg(np.array([1000.0]))[0] == pytest.approx(-6.7622, abs=1e-4)
    assert packet.angles_deg[0] == pytest.approx(223.78125 - 6.7622, abs=1e-3)
    assert packet.angles_deg[-1] == pytest.approx(243.46875 - 6.7622, abs=1e-3)


def test_no_return_gets_no_correction():
    packet = decode_scan_packet(manual_packet(bytes(2)))
    assert np.all(packet.distances_mm == 0)
    assert packet.angles_deg[0] == pytest.approx(223.78125)


def test_encoder_matches_hand_built_packet():
    hand = with_checksum(bytes.fromhex("AA 55 00 28 E5 6F BD 79 00 00") + bytes.fromhex("E5 6F") * 40)
    assert encode_scan_packet(False, 0x6FE5 / 128, 0x79BD / 128, np.full(40, 7161.25)) == hand


def test_start_packet_reports_frequency_and_wraps_angles():
    packet = decode_scan_packet(encode_scan_packet(True, 350.0, 10.0, np.full(5, 800.0), frequency_hz=7.5))
    assert packet.start and packet.frequency_hz == pytest.approx(7.5)
    first_level = packet.angles_deg - angle_correction_deg(packet.distances_mm)
    assert np.unwrap(np.radians(first_level)) == pytest.approx(np.radians([350, 355, 360, 365, 370]), abs=1e-3)
    assert np.all((packet.angles_deg >= 0) & (packet.angles_deg < 360))


def test_bad_checksum_and_check_bit_are_rejected():
    good = encode_scan_packet(False, 10.0, 20.0, np.full(3, 500.0))
    with pytest.raises(ChecksumError):
        decode_scan_packet(good[:-1] + bytes([good[-1] ^ 1]))
    no_check_bit = good[:4] + bytes([good[4] & 0xFE]) + good[5:]
    with pytest.raises(YdlidarError):
        decode_scan_packet(no_check_bit)


def test_response_header_and_device_info():
    header = ResponseHeader.parse(bytes.fromhex("A5 5A 05 00 00 40 81"))  # the manual's reply to A5 60
    assert header == ResponseHeader(5, 1, 0x81)
    assert header.encode() == bytes.fromhex("A5 5A 05 00 00 40 81")
    info = DeviceInfo.parse(bytes([6, 1, 5, 2]) + bytes(16))
    assert (info.model, info.firmware, info.hardware) == (6, (1, 5), 2)
    with pytest.raises(YdlidarError):
        ResponseHeader.parse(b"\xa5\x5b\x05\x00\x00\x40\x81")


def packets(n: int, start: float = 0.0) -> list[bytes]:
    return [encode_scan_packet(k == 0, start + 20 * k, start + 20 * k + 10, np.full(8, 1000.0 + k)) for k in range(n)]


def test_parser_resyncs_after_garbage_and_counts_bad_checksums():
    p = packets(4)
    corrupt = p[1][:12] + bytes([p[1][12] ^ 0xFF]) + p[1][13:]
    stream = b"\x00\xaa\x55\x13garbage\xaa" + p[0] + b"\xaa\x55" + corrupt + b"\x01\x02" + p[2] + p[3]
    parser = ScanPacketParser()
    out = []
    for i in range(0, len(stream), 3):  # split packets
        out += parser.feed(stream[i : i + 3])
    assert [pk.distances_mm[0] for pk in out] == [1000.0, 1002.0, 1003.0]
    assert parser.bad_checksums == 1
    assert parser.packets == 3


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_parser_never_raises_on_arbitrary_bytes(data):
    parser = ScanPacketParser()
    for i in range(0, len(data), 37):
        parser.feed(data[i : i + 37])


@settings(max_examples=150, deadline=None)
@given(garbage=st.binary(max_size=300), chunk=st.integers(1, 64))
def test_parser_recovers_the_packets_after_garbage(garbage, chunk):
    valid = packets(12)  # enough bytes after the garbage to outlast any false header
    stream = garbage + b"".join(valid)
    parser = ScanPacketParser()
    out = []
    for i in range(0, len(stream), chunk):
        out += parser.feed(stream[i : i + chunk])
    decoded = [pk.distances_mm[0] for pk in out]
    assert decoded[-len(valid) :] == [1000.0 + k for k in range(len(valid))]


def revolution(samples: list[tuple[float, float]]) -> list:
    """Decode packets each holding one (clockwise degrees, mm) sample, start packet first."""
    return [decode_scan_packet(encode_scan_packet(k == 0, a, a, [d])) for k, (a, d) in enumerate(samples)]


def corrected(cw_deg: float, mm: float) -> float:
    """First-level angle whose corrected angle is ``cw_deg`` (so a sample lands exactly there)."""
    return cw_deg - angle_correction_deg(np.array([mm]))[0]


def test_revolution_is_counter_clockwise_and_binned():
    cfg = X4Config(beams=360)
    assembler = RevolutionAssembler(cfg)
    samples = [(corrected(0.0, 1500), 1500), (corrected(90.0, 2000), 2000), (corrected(270.0, 500), 500)]
    for pk in revolution(samples):
        assert assembler.add(pk, 1.0) is None
    scan = assembler.add(revolution([(0.0, 0.0)])[0], 2.0)  # the next revolution's start packet
    assert scan.stamp == 1.0
    assert scan.angle_min == pytest.approx(-math.pi) and scan.angle_increment == pytest.approx(2 * math.pi / 360)
    assert np.count_nonzero(scan.valid_mask()) == 3
    pts = scan.points()
    expected = np.array([[1.5, 0.0], [0.0, -2.0], [0.0, 0.5]])  # lidar clockwise 90 deg = the robot's right
    assert pts[np.lexsort(pts.T)] == pytest.approx(expected[np.lexsort(expected.T)], abs=1e-3)


def test_out_of_range_and_mount_yaw():
    assembler = RevolutionAssembler(X4Config(beams=720, mount_yaw_deg=-90.0))  # lidar 0 deg points right
    samples = [(corrected(0.0, 3000), 3000), (corrected(10, 50), 50), (corrected(20, 11000), 11000), (30, 0)]
    for pk in revolution(samples):
        assembler.add(pk, 0.0)
    scan = assembler.add(revolution([(0.0, 0.0)])[0], 1.0)
    assert np.count_nonzero(scan.valid_mask()) == 1
    assert scan.points() == pytest.approx(np.array([[0.0, -3.0]]), abs=1e-3)


def test_packets_before_the_first_start_packet_are_dropped():
    assembler = RevolutionAssembler(X4Config())
    later = revolution([(0.0, 0.0), (5.0, 1000.0)])[1]
    assert assembler.add(later, 0.0) is None
    assert assembler.orphan_packets == 1


def distance_to_walls(points: np.ndarray, world: SegmentWorld) -> np.ndarray:
    p, q = world.segments[:, :2], world.segments[:, 2:]
    e = q - p
    t = np.clip(np.einsum("kmi,mi->km", points[:, None, :] - p, e) / np.einsum("mi,mi->m", e, e), 0, 1)
    nearest = p + t[..., None] * e
    return np.linalg.norm(points[:, None, :] - nearest, axis=-1).min(axis=1)


def test_driver_on_fake_x4_sees_the_world_geometry():
    world = SegmentWorld.room_with_box()
    pose = Pose2(-0.4, 0.3, 0.7)
    with FakeX4(world, lambda: pose) as fake:
        with YdlidarX4(X4Config(port=fake.path, motor_spinup_s=0.0)) as lidar:
            scans = [s for _, s in zip(range(2), lidar.scans())]
            stats = lidar.stats
        deadline = time.monotonic() + 2.0
        while fake.scanning and time.monotonic() < deadline:
            time.sleep(0.01)
    assert fake.commands[:4] == [b"\xa5\x65", b"\xa5\x90", b"\xa5\x91", b"\xa5\x60"]
    assert fake.commands[-1] == b"\xa5\x65"  # close() stops the scan
    assert stats.frequency_hz == pytest.approx(10.0) and not stats.motor_line  # a pty has no DTR
    points = pose.transform_points(scans[-1].points())
    assert len(points) > 400
    assert np.percentile(distance_to_walls(points, world), 95) < 0.02


def test_driver_survives_garbage_split_writes_and_bad_checksums():
    faults = FaultConfig(garbage_rate=0.3, corrupt_rate=0.1, split_writes=True)
    with FakeX4(faults=faults, seed=3) as fake:
        with YdlidarX4(X4Config(port=fake.path, motor_spinup_s=0.0)) as lidar:
            scans = [s for _, s in zip(range(4), lidar.scans())]
            stats = lidar.stats
    assert len(scans) == 4
    assert stats.bad_checksums >= 1 and stats.discarded_bytes > 0
    assert all(np.count_nonzero(s.valid_mask()) > 300 for s in scans)


def test_unplug_raises_and_reopen_resumes(tmp_path):
    link = str(tmp_path / "ydlidar")
    with FakeX4(link_path=link) as fake:
        lidar = YdlidarX4(X4Config(port=link, motor_spinup_s=0.0, stall_timeout_s=1.0))
        lidar.open()
        scans = lidar.scans()
        next(scans)
        fake.unplug()
        with pytest.raises(YdlidarError):
            for _ in scans:
                pass
        lidar.close()
        with pytest.raises(YdlidarError, match="cannot open"):
            lidar.open()
        fake.replug()
        lidar.open()
        assert next(lidar.scans()).ranges.shape == (720,)
        lidar.close()


def test_silent_port_gives_a_clear_error():
    link = PtyLink()
    link.plug()
    try:
        with pytest.raises(YdlidarError, match="no answer"):
            YdlidarX4(X4Config(port=link.path, command_timeout_s=0.2)).open()
    finally:
        link.unplug()


def test_close_from_another_thread_ends_the_iteration():
    with FakeX4() as fake:
        lidar = YdlidarX4(X4Config(port=fake.path, motor_spinup_s=0.0))
        lidar.open()
        got = []
        reader = threading.Thread(target=lambda: got.extend(lidar.scans()))
        reader.start()
        while not got:
            reader.join(0.05)
        lidar.close()
        reader.join(2.0)
        assert not reader.is_alive()
