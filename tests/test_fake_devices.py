"""The fake devices: ray casting, the robot pairing, the fake camera and its link, and the command line later
end-to-end tests use."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common.types import Pose2
from hardware.camera_link import CameraLink, LineParser, parse_line
from hardware.fakes import FakeCamera, FakeCameraConfig, FakeRobot, FaultConfig, SegmentWorld
from hardware.rvr import RvrConfig, SpheroRvr
from hardware.ydlidar import X4Config, YdlidarX4

ROOT = Path(__file__).resolve().parents[1]


def test_room_ray_casting():
    world = SegmentWorld.room_with_box()  # 6 x 4 m, box over x 1.0..1.6, y 0.5..1.1
    r = world.ranges(Pose2(0, 0, 0), np.array([0.0, math.pi / 2, math.pi, -math.pi / 2, math.atan2(0.8, 1.0)]))
    assert r == pytest.approx([3.0, 2.0, 3.0, 2.0, math.hypot(1.0, 0.8)])
    assert np.isinf(SegmentWorld(np.array([[5, -1, 5, 1]])).ranges(Pose2(0, 0, 0), np.array([math.pi]))).all()


def test_robot_lidar_follows_the_rvr():
    robot = FakeRobot(Pose2(0.0, -1.0, 0.0))
    robot.start()
    try:
        with YdlidarX4(X4Config(port=robot.x4.path, motor_spinup_s=0.0)) as lidar, SpheroRvr(
            RvrConfig(port=robot.rvr.path, wake_delay_s=0.0)
        ) as rvr:
            ahead = lambda scan: float(np.nanmedian(scan.ranges[355:366]))  # beams around 0 rad
            before = ahead(next(lidar.scans()))
            t_end = time.monotonic() + 0.6
            for _ in rvr.odometry():
                rvr.drive_tank(1.0, 1.0)
                if time.monotonic() > t_end:
                    break
            rvr.stop()
            moved = robot.rvr.pose.x
            settle = time.monotonic() + 0.5  # read past what queued up in the port while driving
            for scan in lidar.scans():
                if time.monotonic() > settle:
                    break
            after = ahead(scan)
    finally:
        robot.stop()
    assert moved > 0.3
    assert after == pytest.approx(before - moved, abs=0.05)


def test_command_line_prints_paths_and_serves_until_terminated(tmp_path):
    link = tmp_path / "x4"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hardware.fakes", "x4", "--link", str(link), "--hz", "8"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout.readline().split() == ["x4", str(link)]
        with YdlidarX4(X4Config(port=str(link), motor_spinup_s=0.0)) as lidar:
            scan = next(lidar.scans())
            assert lidar.stats.frequency_hz == pytest.approx(8.0)
        assert np.count_nonzero(scan.valid_mask()) > 300
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0
    assert not link.exists()


# --------------------------------------------------------------------------- the fake camera


def camera_between(observer: Pose2, other: Pose2, **config) -> FakeCamera:
    return FakeCamera(SegmentWorld.room_with_box(), lambda: observer, lambda: [other], FakeCameraConfig(**config))


def test_the_fake_camera_sees_robots_in_its_field_of_view_within_range_and_line_of_sight():
    ahead = camera_between(Pose2(-2, 0, 0), Pose2(-1, 0.5, 0)).in_view()
    assert ahead == pytest.approx((math.hypot(1, 0.5), math.atan(0.5)))
    assert camera_between(Pose2(-2, 0, math.pi), Pose2(-1, 0.5, 0)).in_view() is None  # behind it
    assert camera_between(Pose2(-2, 0, 0), Pose2(-2, 1, 0)).in_view() is None  # 90 deg off: outside 69 deg
    assert camera_between(Pose2(-2, 0, 0), Pose2(1.5, 0, 0)).in_view() is None  # 3.5 m: beyond 3 m
    assert camera_between(Pose2(0.5, 0.8, 0), Pose2(2.2, 0.8, 0)).in_view() is None  # the box is in between
    assert camera_between(Pose2(0.5, 0.8, 0), Pose2(2.2, 0.8, 0), max_range=5.0).in_view() is None
    near_far = FakeCamera(SegmentWorld.room_with_box(), lambda: Pose2(-2, 0, 0),
                          lambda: [Pose2(0, 0, 0), Pose2(-1, 0, 0)])
    assert near_far.in_view()[0] == pytest.approx(1.0)  # the nearest blob is the one reported


def test_fake_camera_lines_reach_the_runtime_link_with_noise_and_bad_lines_counted():
    camera = camera_between(Pose2(-2, 0, 0), Pose2(-0.5, -0.4, 0), range_sigma=0.02, bearing_sigma=0.01)
    camera.faults = FaultConfig(garbage_rate=0.3)
    truth = camera.in_view()
    camera.start()
    link = CameraLink(camera.path)
    try:
        link.open()
        fixes = []
        deadline = time.monotonic() + 5.0
        while len(fixes) < 20 and time.monotonic() < deadline:
            detection = link.poll(timeout_s=0.5)
            if detection is not None:
                assert detection.robot_seen and detection.red_pixels > 500
                fixes.append(detection.sighting)
        link.close()
    finally:
        camera.stop()
    assert len(fixes) == 20 and all(f.robot_id is None and 0 < f.confidence <= 1 for f in fixes)
    assert np.median([f.range for f in fixes]) == pytest.approx(truth[0], abs=0.03)
    assert np.median([f.bearing for f in fixes]) == pytest.approx(truth[1], abs=0.02)
    assert np.std([f.range for f in fixes]) > 0.002  # noisy, as a stereo camera is
    assert camera.garbage_bursts > 0 and link.stats()["bad_lines"] > 0


@pytest.mark.parametrize("line, expected", [
    (b"1200 1 1.5000 -0.20000 0.800", (1200, True, (1.5, -0.2, 0.8))),
    (b"12 0 - - -", (12, False, None)),
    (b"900 1 - - -", (900, True, None)),  # a robot, but no depth
    (b"1200 1 nan 0.1 0.5", None), (b"1200 1 1.0 4.0 0.5", None), (b"1200 1 1.0 0.1 0", None),
    (b"1200 0 1.0 0.1 0.5", None), (b"-3 0 - - -", None), (b"\xff\x00garbage", None), (b"", None), (b"1 1 1 1", None),
])
def test_camera_link_lines_parse_or_are_refused(line, expected):
    detection = parse_line(line, 3.0)
    if expected is None:
        assert detection is None
        return
    red, seen, fix = expected
    assert (detection.stamp, detection.red_pixels, detection.robot_seen) == (3.0, red, seen)
    s = detection.sighting
    assert (None if s is None else (s.range, s.bearing, s.confidence)) == (None if fix is None else pytest.approx(fix))


def test_an_endless_line_is_dropped_without_growing_the_buffer():
    parser = LineParser()
    assert parser.feed(b"7" * 5000) == [] and parser.pending <= 96
    assert parser.feed(b"77\n5 0 - - -\n") == [b"5 0 - - -"] and parser.malformed == 1


def test_swarm_command_line_serves_a_camera_per_robot(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "hardware.fakes", "swarm", "--dir", str(tmp_path), "--pose=-2,0,0", "--pose=-1,0.2,0"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True,
    )
    try:
        names = [proc.stdout.readline().split()[0] for _ in range(6)]
        assert sorted(names) == ["camera-0", "camera-1", "rvr-0", "rvr-1", "x4-0", "x4-1"]
        link = CameraLink(str(tmp_path / "camera-0"))
        link.open()
        seen = link.poll(timeout_s=3.0)
        link.close()
        assert seen.sighting.range == pytest.approx(math.hypot(1.0, 0.2), abs=0.15)
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0
