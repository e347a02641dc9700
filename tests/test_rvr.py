"""Sphero RVR: packet format, escaping, stream resynchronisation, odometry frames, the driver on a pty."""

from __future__ import annotations

import math
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.types import Pose2
from hardware import rvr
from hardware.fakes import FakeRvr, FaultConfig, PtyLink
from hardware.rvr import (
    LOCATOR,
    QUATERNION,
    OdometryDecoder,
    RvrConfig,
    RvrError,
    RvrPacket,
    RvrPacketParser,
    SpheroRvr,
    decode_frame,
    locator_to_odometry_pose,
    quaternion_yaw,
)


def test_encodes_the_bytes_spheros_own_library_sends():
    # Sphero's micro:bit library wakes the RVR with exactly these bytes.
    wake = RvrPacket(0x13, 0x0D, 0x00, b"", flags=0x3E, target=0x11, source=0x01)
    assert wake.encode() == bytes.fromhex("8D 3E 11 01 13 0D 00 8F D8")


def test_decodes_a_streaming_notification_captured_from_an_rvr():
    # Posted on the Sphero community forum: an ambient-light sample, token 4.
    packet = decode_frame(bytes.fromhex("28 01 18 3D FF 04 00 02 D6 BF E7"))
    assert (packet.device, packet.command, packet.sequence) == (0x18, 0x3D, 0xFF)
    assert (packet.target, packet.source, packet.error) == (None, 0x01, None)
    assert packet.payload == bytes.fromhex("04 00 02 D6 BF")


def test_special_bytes_are_escaped_and_restored():
    packet = RvrPacket(0x1A, 0x1A, 0x8D, bytes([0x8D, 0xD8, 0xAB, 0x00]), 0x0A, 0x11, 0x01)
    wire = packet.encode()
    assert wire[0] == rvr.SOP and wire[-1] == rvr.EOP
    inner = wire[1:-1]
    assert rvr.SOP not in inner and rvr.EOP not in inner
    assert bytes.fromhex("AB 05 AB 50 AB 23") in inner
    assert decode_frame(inner) == packet


def test_response_carries_its_error_code():
    reply = RvrPacket(0x16, 0x33, 7, b"", 0x08, 0x01, 0x12, error=0x0A)
    decoded = decode_frame(reply.encode()[1:-1])
    assert decoded.is_response and decoded.error == 0x0A and decoded.sequence == 7


def test_bad_checksum_and_bad_escape_are_rejected():
    inner = bytearray(RvrPacket(0x13, 0x0D, 1, b"", 0x1A, 0x11, 0x01).encode()[1:-1])
    inner[-1] ^= 0x01
    with pytest.raises(rvr.RvrChecksumError):
        decode_frame(bytes(inner))
    with pytest.raises(RvrError):
        decode_frame(bytes.fromhex("1A 11 AB 99 13 0D 01 00"))


def frames(n: int) -> list[RvrPacket]:
    return [RvrPacket(0x18, 0x3D, k, bytes([2, k, 0x8D, 0xAB]), 0x08, None, 0x12) for k in range(n)]


def test_parser_resyncs_counts_and_handles_split_packets():
    good = frames(3)
    bad = bytearray(good[1].encode())
    bad[-2] ^= 0x01  # checksum byte (not an escape here)
    stream = b"\x00\xd8junk\x8d\x01\x02" + good[0].encode() + bytes(bad) + b"\xab" + good[2].encode()
    parser = RvrPacketParser()
    out = []
    for b in stream:
        out += parser.feed(bytes([b]))
    assert [p.sequence for p in out] == [0, 2]
    assert parser.bad_checksums == 1
    assert parser.malformed == 1  # the frame cut short by the next SOP


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=800))
def test_parser_never_raises_on_arbitrary_bytes(data):
    parser = RvrPacketParser()
    for i in range(0, len(data), 29):
        parser.feed(data[i : i + 29])


@settings(max_examples=150, deadline=None)
@given(garbage=st.binary(max_size=300), chunk=st.integers(1, 50))
def test_parser_recovers_the_packets_after_garbage(garbage, chunk):
    valid = frames(4)
    stream = garbage + b"".join(p.encode() for p in valid)
    parser = RvrPacketParser()
    out = []
    for i in range(0, len(stream), chunk):
        out += parser.feed(stream[i : i + chunk])
    assert out[-len(valid) :] == valid


def test_streaming_values_are_scaled_onto_the_service_range():
    assert LOCATOR.decode(struct.pack(">II", 0, 0xFFFFFFFF)) == (-16000.0, 16000.0)
    x, y = LOCATOR.decode(LOCATOR.encode((1.25, -0.5)))
    assert x == pytest.approx(1.25, abs=1e-5) and y == pytest.approx(-0.5, abs=1e-5)
    assert QUATERNION.decode(struct.pack(">4I", *[0x7FFFFFFF] * 4)) == pytest.approx((0.0,) * 4, abs=1e-9)
    with pytest.raises(RvrError):
        LOCATOR.decode(b"\x00" * 4)


def test_locator_frame_converts_to_rep103():
    # RVR locator: Y forward, X right. Half a metre to the left, a metre ahead, facing left.
    pose = locator_to_odometry_pose(-0.5, 1.0, math.pi / 2)
    assert (pose.x, pose.y, pose.theta) == pytest.approx((1.0, 0.5, math.pi / 2))
    assert quaternion_yaw(math.cos(0.3), 0.0, 0.0, math.sin(0.3)) == pytest.approx(0.6)


def notification(service: rvr.StreamingService, values: tuple[float, ...], status: int = 0) -> RvrPacket:
    payload = bytes([status << 4 | service.token]) + service.encode(values)
    return RvrPacket(0x18, 0x3D, 0xFF, payload, 0x08, None, 0x12)


def test_odometry_decoder_pairs_locator_with_latest_yaw():
    decoder = OdometryDecoder()
    assert decoder.add(notification(LOCATOR, (0.0, 1.0)), 0.0) is None  # no yaw yet
    yaw = 0.4
    assert decoder.add(notification(QUATERNION, (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))), 0.1) is None
    odom = decoder.add(notification(LOCATOR, (0.2, 1.0)), 0.2)
    assert odom.stamp == 0.2
    assert (odom.pose.x, odom.pose.y, odom.pose.theta) == pytest.approx((1.0, -0.2, yaw), abs=1e-5)
    assert decoder.add(notification(LOCATOR, (0.2, 1.0), status=1), 0.3) is None
    assert decoder.invalid == 1


def open_rvr(path: str, **kw) -> SpheroRvr:
    robot = SpheroRvr(RvrConfig(port=path, wake_delay_s=0.0, **kw))
    robot.open()
    return robot


def drive_for(robot: SpheroRvr, left: float, right: float, samples: int) -> list:
    out = []
    for odom in robot.odometry():
        out.append(odom)
        robot.drive_tank(left, right)
        if len(out) == samples:
            return out
    return out


def test_driver_wakes_sets_leds_red_and_streams_rep103_odometry():
    with FakeRvr(Pose2(1.0, 2.0, 0.5)) as fake:
        robot = open_rvr(fake.path, control_timeout_ms=300)
        assert fake.awake and fake.leds == [(255, 0, 0)] * 10
        assert fake.control_timeout_ms == 300
        ahead = drive_for(robot, 0.5, 0.5, 10)[-1].pose
        assert ahead.x > 0.1 and abs(ahead.y) < 0.01 and abs(ahead.theta) < 0.01  # odometry starts at 0
        turned = drive_for(robot, 0.1, 0.4, 10)[-1].pose
        assert turned.theta > 0.2 and turned.y > 0  # right wheel faster: counter-clockwise, to the left
        truth = Pose2(1.0, 2.0, 0.5).between(fake.pose)
        assert turned.distance(truth) < 0.1
        robot.close()
        deadline = time.monotonic() + 2.0
        while fake.commands[-1].command != 0x43 and time.monotonic() < deadline:
            time.sleep(0.01)
    sent = [(p.device, p.command) for p in fake.commands]
    assert sent[-3:] == [(0x18, 0x3B), (0x16, 0x01), (0x16, 0x43)]  # stop streaming, motors off, restore timeout
    assert fake.commands[-2].payload == bytes(4)


def test_driver_survives_garbage_split_writes_and_bad_checksums():
    faults = FaultConfig(garbage_rate=0.3, corrupt_rate=0.1, split_writes=True)
    with FakeRvr(faults=faults, seed=5) as fake:
        robot = open_rvr(fake.path, reply_timeout_s=0.3, stream_period_ms=33)
        odometry = drive_for(robot, 0.3, 0.3, 40)
        stats = robot.stats
        robot.close()
    assert len(odometry) == 40
    assert stats.bad_checksums >= 1 and stats.discarded_bytes > 0
    assert odometry[-1].pose.x > odometry[0].pose.x


def test_asleep_rvr_stalls_then_reopen_wakes_it(tmp_path):
    link = str(tmp_path / "rvr")
    with FakeRvr(link_path=link) as fake:
        robot = open_rvr(link, stall_timeout_s=0.3)
        stream = robot.odometry()
        next(stream)
        fake.sleep()
        with pytest.raises(RvrError, match="asleep"):
            for _ in stream:
                pass
        robot.open()
        next(robot.odometry())
        assert fake.awake
        robot.close()


def test_refused_commands_are_counted():
    with FakeRvr() as fake:
        robot = open_rvr(fake.path)
        stream = robot.odometry()
        next(stream)
        with fake._lock:
            fake.awake = False  # drive commands now fail with target unavailable
        robot.drive_tank(0.2, 0.2)
        for _, _ in zip(range(5), stream):
            pass
        assert robot.stats.error_replies == {(0x16, 0x33): 1}
        robot.close()


def test_silent_port_gives_a_clear_error():
    link = PtyLink()
    link.plug()
    try:
        with pytest.raises(RvrError, match="no reply"):
            open_rvr(link.path, reply_timeout_s=0.2)
    finally:
        link.unplug()
