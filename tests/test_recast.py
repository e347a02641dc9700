"""benchmarks/recast.py: scans cast anew at the reference poses agree with the reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.recast import Caster, dominant_direction, recast
from common.raycast import Fan, Occluders, cast_fans
from common.types import Odometry, Pose2, Scan
from graphslam.readers import open_log
from graphslam.readers.carmen import flaser_angle_increment
from graphslam.trajectory import write_tum
from occupancy.map_image import FREE, OCCUPIED, MapImage


def test_a_beam_returns_where_it_enters_the_first_occupied_cell():
    image = MapImage.blank(-2.0, -2.0, 2.0, 2.0, 0.05, FREE)
    row, col = image.world_to_cell(1.02, 0.0)
    image.pixels[:, col] = OCCUPIED  # a wall filling x in [1.00, 1.05)
    caster = Caster(image)
    angles = np.array([0.0, 0.3, -0.6, math.pi])
    expected = [1.0, 1.0 / math.cos(0.3), 1.0 / math.cos(0.6), math.inf]
    assert np.allclose(caster.cast(Pose2(0.0, 0.0, 0.0), angles), expected, rtol=0, atol=1e-9)
    # the same beams from a robot turned by 90 degrees
    turned = caster.cast(Pose2(0.0, 0.0, math.pi / 2), angles - math.pi / 2)
    assert np.allclose(turned, expected, rtol=0, atol=1e-9)
    assert np.isinf(caster.cast(Pose2(0.0, 0.0, 0.0), np.array([0.0]), max_range=0.9)).all()


ROOM = np.array([[-2.0, -2.0, 2.0, -2.0], [2.0, -2.0, 2.0, 2.0], [2.0, 2.0, -2.0, 2.0], [-2.0, 2.0, -2.0, -2.0]])


def test_a_recast_log_keeps_the_odometry_and_puts_the_scans_at_the_reference(tmp_path):
    n_beams = 181
    fan = Fan(-math.pi / 2, flaser_angle_increment(n_beams), n_beams)
    truth = [Pose2(-1.0 + 0.1 * k, 0.3 * math.sin(0.2 * k), 0.1 * k) for k in range(20)]
    # the wheels drift away from the reference: 0.02 rad more turn per step
    odometry = [Pose2(p.x, p.y, p.theta + 0.02 * k) for k, p in enumerate(truth)]
    lines = []
    for k, (p, o) in enumerate(zip(truth, odometry)):
        ranges = cast_fans(np.array([[p.x, p.y]]), np.array([p.theta]), fan, Occluders.walls(ROOM), 80.0)[0]
        stamp = 1000.0 + 0.5 * k
        lines.append(f"ODOM {o.x} {o.y} {o.theta} 0 0 0 {stamp} host {stamp}")
        values = " ".join(f"{r:.3f}" for r in ranges)
        lines.append(f"FLASER {n_beams} {values} {o.x} {o.y} {o.theta} {o.x} {o.y} {o.theta} {stamp} host {stamp}")
    log = tmp_path / "room.clf"
    log.write_text("\n".join(lines) + "\n")
    write_tum(tmp_path / "room.gt.tum", [(1000.0 + 0.5 * k, p) for k, p in enumerate(truth)])

    short = tmp_path / "short"  # a reference that ends before the log does is refused, not extrapolated
    short.mkdir()
    (short / "room.clf").write_text(log.read_text())
    write_tum(short / "room.gt.tum", [(1000.0 + 0.5 * k, p) for k, p in enumerate(truth[:10])])
    with pytest.raises(ValueError, match="10 of 20 scans lie outside"):
        recast(short / "room.clf", tmp_path / "nowhere")

    out = recast(log, tmp_path / "recast", sigma=0.005)
    made = out.stat().st_mtime_ns
    assert recast(log, tmp_path / "recast", sigma=0.005) == out and out.stat().st_mtime_ns == made  # kept
    assert recast(log, tmp_path / "recast", sigma=0.02).stat().st_mtime_ns != made  # other settings: made anew
    recast(log, tmp_path / "recast", sigma=0.005)  # back to the copy the checks below are for
    assert (tmp_path / "recast" / "room.gt.tum").read_text() == (tmp_path / "room.gt.tum").read_text()
    before, after = list(open_log(log)), list(open_log(out))
    assert [type(i) for i in after] == [type(i) for i in before]
    assert [i.stamp for i in after] == [i.stamp for i in before]
    for a, b in zip(after, before):
        if isinstance(b, Odometry):
            assert a.pose.distance(b.pose) < 1e-6 and abs(a.pose.theta - b.pose.theta) < 1e-6
    scans = [i for i in after if isinstance(i, Scan)]
    for p, scan in zip(truth, scans):
        assert scan.valid_mask().mean() > 0.95
        world = p.transform_points(scan.points())
        to_wall = np.min(np.abs(np.column_stack((world[:, 0] - 2.0, world[:, 0] + 2.0, world[:, 1] - 2.0, world[:, 1] + 2.0))), axis=1)
        # one 5 cm cell of the drawn wall and the range noise: the wall is where the reference says
        assert np.percentile(to_wall, 95) < 0.06


def test_the_map_is_drawn_along_the_direction_the_path_mostly_follows():
    turn = math.radians(30.0)
    # a rectangle's sides, walked at 30 degrees, and a short diagonal step that must not outweigh them
    corners = [(0.0, 0.0), (10.0, 0.0), (10.0, 4.0), (0.0, 4.0), (0.0, 0.0), (0.5, 0.5)]
    poses = [Pose2(0.0, 0.0, turn).compose(Pose2(x, y, 0.0)) for x, y in corners]
    assert dominant_direction(poses) == pytest.approx(turn, abs=0.05)
    # directions are taken modulo 90 degrees: the same rectangle walked at 120 degrees
    poses = [Pose2(0.0, 0.0, turn + math.pi / 2).compose(Pose2(x, y, 0.0)) for x, y in corners]
    assert dominant_direction(poses) == pytest.approx(turn, abs=0.05)
