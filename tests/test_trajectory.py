"""TUM trajectory files: round trip, evo-compatible layout, clear errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common.types import Pose2
from graphslam.trajectory import (
    TrajectoryError,
    read_tum,
    write_tum,
    yaw_from_quaternion,
)

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def test_round_trip_keeps_stamps_and_poses(tmp_path):
    poses = [(1000.25, Pose2(1.0, -2.0, 0.3)), (1000.5, Pose2(-3.5, 0.25, 3.1)), (1001.0, Pose2(0, 0, -3.1))]
    path = tmp_path / "t.tum"
    assert write_tum(path, poses) == 3
    stamps, xyt = read_tum(path)
    assert stamps == pytest.approx([p[0] for p in poses])
    assert xyt[:, :2] == pytest.approx(np.array([[p.x, p.y] for _, p in poses]), abs=1e-6)
    assert xyt[:, 2] == pytest.approx([p.theta for _, p in poses], abs=1e-8)


def test_written_lines_are_tum_with_unit_planar_quaternions(tmp_path):
    path = tmp_path / "t.tum"
    write_tum(path, [(1.0, Pose2(1.0, 2.0, math.pi / 2))])
    rows = np.loadtxt(path, comments="#", ndmin=2)
    assert rows.shape == (1, 8)
    stamp, x, y, z, qx, qy, qz, qw = rows[0]
    assert (stamp, x, y, z, qx, qy) == (1.0, 1.0, 2.0, 0.0, 0.0, 0.0)
    assert (qz, qw) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))


def test_yaw_of_tilted_and_unnormalised_quaternions():
    half = 0.4
    assert yaw_from_quaternion(0.0, 0.0, 3 * math.sin(half), 3 * math.cos(half)) == pytest.approx(0.8)
    # roll of 0.2 then yaw of 0.8 (ZYX): the yaw is still 0.8
    cr, sr, cy, sy = math.cos(0.1), math.sin(0.1), math.cos(0.4), math.sin(0.4)
    assert yaw_from_quaternion(sr * cy, sr * sy, cr * sy, cr * cy) == pytest.approx(0.8)


def test_comments_blank_lines_and_commas_are_accepted(tmp_path):
    path = tmp_path / "t.tum"
    path.write_text("# header\n\n1.0 0 0 0 0 0 0 1\n2.0,1,0,0,0,0,0,1\n")
    stamps, poses = read_tum(path)
    assert list(stamps) == [1.0, 2.0] and poses[1, 0] == 1.0


@pytest.mark.parametrize(
    ("content", "expected"),
    [("", "no poses"), ("# only\n", "no poses"), ("1 2 3\n", ":1: expected 8"), ("1 0 0 0 0 0 0 1\nx y\n", ":2:")],
)
def test_malformed_files_raise_one_line_errors(tmp_path, content, expected):
    path = tmp_path / "bad.tum"
    path.write_text(content)
    with pytest.raises(TrajectoryError, match=expected) as info:
        read_tum(path)
    assert "\n" not in str(info.value)


def test_missing_file_raises_trajectory_error(tmp_path):
    with pytest.raises(TrajectoryError, match="absent.tum"):
        read_tum(tmp_path / "absent.tum")


def test_shared_ground_truth_reads():
    path = DATA / "intel-semisynth.gt.tum"
    if not path.exists():
        pytest.skip("shared data file intel-semisynth.gt.tum not present (../shared/data)")
    trajectory = read_tum(path)
    assert len(trajectory.stamps) == 910
    assert np.all(np.diff(trajectory.stamps) > 0)
    assert trajectory.poses[0] == pytest.approx([0.600266, -0.032033, 2 * math.atan2(-0.176404537, 0.984317753)])
