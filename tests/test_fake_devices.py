"""The fake devices: ray casting, the robot pairing, and the command line later end-to-end tests use."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common.types import Pose2
from hardware.fakes import FakeRobot, SegmentWorld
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
