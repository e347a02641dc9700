"""CARMEN log reader: record formats, odometry source, bad input skipped and counted."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.types import Odometry, Pose2, Scan
from graphslam.readers import CarmenReader, LogError, open_log
from graphslam.readers.carmen import flaser_angle_increment

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def flaser(stamp: float, ranges, pose=(0.0, 0.0, 0.0)) -> str:
    values = " ".join(str(r) for r in ranges)
    x, y, th = pose
    return f"FLASER {len(ranges)} {values} {x} {y} {th} {x} {y} {th} {stamp} host {stamp}"


def odom(stamp: float, x: float, y: float, th: float) -> str:
    return f"ODOM {x} {y} {th} 0 0 0 {stamp} host {stamp}"


def robotlaser(stamp: float, ranges, robot=(0.0, 0.0, 0.0)) -> str:
    values = " ".join(str(r) for r in ranges)
    rx, ry, rth = robot
    return (
        f"ROBOTLASER1 0 -1.5 3.0 0.75 20.0 0.01 0 {len(ranges)} {values} 2 7 7 "
        f"{rx + 0.1} {ry} {rth} {rx} {ry} {rth} 0.3 0.1 0.5 0.2 0 {stamp} host {stamp}"
    )


def rawlaser(stamp: float, ranges) -> str:
    values = " ".join(str(r) for r in ranges)
    return f"RAWLASER1 0 -1.0 2.0 0.5 8.0 0.01 0 {len(ranges)} {values} 0 {stamp} host {stamp}"


def write_log(tmp_path: Path, lines: list[str], name: str = "log.clf") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def xyt(pose: Pose2) -> tuple[float, float, float]:
    return (pose.x, pose.y, pose.theta)


def split(items):
    odometry = [i for i in items if isinstance(i, Odometry)]
    scans = [i for i in items if isinstance(i, Scan)]
    return odometry, scans


@pytest.mark.parametrize(("n", "degrees"), [(180, 1.0), (181, 1.0), (360, 0.5), (361, 0.5)])
def test_flaser_beam_spacing(n, degrees):
    assert flaser_angle_increment(n) == pytest.approx(math.radians(degrees))


def test_odometry_from_flaser_pose_fields_without_odom_lines(tmp_path):
    lines = ["# a comment", flaser(1.0, [1.0] * 181, (0, 0, 0)), flaser(2.0, [2.0] * 181, (1.5, -0.5, 0.3))]
    reader = open_log(write_log(tmp_path, lines))
    assert reader.has_odometry
    odometry, scans = split(list(reader))
    assert [xyt(o.pose) for o in odometry] == [(0, 0, 0), pytest.approx((1.5, -0.5, 0.3))]
    assert [s.stamp for s in scans] == [1.0, 2.0]
    assert scans[0].angle_min == pytest.approx(-math.pi / 2)
    assert scans[0].angles[-1] == pytest.approx(math.pi / 2)
    assert reader.stats == {"odometry": 2, "scans": 2}


def test_odom_lines_win_over_flaser_pose_fields(tmp_path):
    lines = [
        odom(1.0, 0.0, 0.0, 0.0),
        flaser(1.0, [1.0] * 180, (9.0, 9.0, 1.0)),
        odom(1.5, 0.5, 0.1, 0.05),
        flaser(2.0, [1.0] * 180, (8.0, 8.0, 1.0)),
    ]
    reader = open_log(write_log(tmp_path, lines))
    items = list(reader)
    assert [type(i).__name__ for i in items] == ["Odometry", "Scan", "Odometry", "Scan"]
    assert xyt(items[2].pose) == pytest.approx((0.5, 0.1, 0.05))
    assert "ODOM" in reader.description


def test_zero_flaser_pose_fields_mean_no_odometry(tmp_path):
    reader = open_log(write_log(tmp_path, [flaser(t, [1.0] * 180) for t in (1.0, 2.0)]))
    assert not reader.has_odometry
    odometry, scans = split(list(reader))
    assert odometry == [] and len(scans) == 2


def test_max_range_readings_are_no_return(tmp_path):
    reader = open_log(write_log(tmp_path, [flaser(1.0, [1.0, 81.91, 81.83, 79.0] + [2.0] * 176)]))
    (scan,) = list(reader)
    assert scan.range_max == 80.0
    assert list(scan.valid_mask()[:4]) == [True, False, False, True]
    reader = open_log(write_log(tmp_path, [flaser(1.0, [1.0, 50.0] + [2.0] * 178)]), flaser_range_max=40.0)
    assert list(next(iter(reader)).valid_mask()[:2]) == [True, False]


def test_robotlaser1_geometry_and_robot_pose(tmp_path):
    lines = [robotlaser(1.0, [1.0, 2.0, 25.0, 3.0, 4.0]), robotlaser(2.0, [1.0] * 5, (1.0, 2.0, 0.5))]
    reader = open_log(write_log(tmp_path, lines))
    assert reader.has_odometry
    odometry, scans = split(list(reader))
    assert odometry[1].stamp == 2.0
    assert xyt(odometry[1].pose) == pytest.approx((1.0, 2.0, 0.5))
    scan = scans[0]
    assert (scan.angle_min, scan.angle_increment, scan.range_max) == (-1.5, 0.75, 20.0)
    assert list(scan.valid_mask()) == [True, True, False, True, True]


def test_rawlaser1_has_no_odometry(tmp_path):
    reader = open_log(write_log(tmp_path, [rawlaser(1.0, [1.0] * 5), rawlaser(1.1, [9.0] * 5)]))
    assert not reader.has_odometry
    odometry, scans = split(list(reader))
    assert odometry == []
    assert scans[1].range_max == 8.0 and not scans[1].valid_mask().any()


def test_one_laser_record_kind_is_read(tmp_path):
    lines = [flaser(1.0, [1.0] * 180), robotlaser(1.0, [1.0] * 5), flaser(2.0, [1.0] * 180)]
    reader = open_log(write_log(tmp_path, lines))
    _, scans = split(list(reader))
    assert [len(s.ranges) for s in scans] == [180, 180]  # the more frequent kind
    assert reader.stats["unused laser record"] == 1


def test_bad_lines_are_skipped_and_counted(tmp_path):
    good = flaser(1.0, [1.0] * 180)
    lines = [
        "# comment lines are not garbage",
        "",
        good,
        "PARAM robot_width 0.5 nohost 0",  # a record kind this reader does not use
        flaser(2.0, [1.0] * 180)[:200],  # cut short
        flaser(2.2, ["banana"] + [1.0] * 179),  # a field that is not a number
        "@@@ ### !!!",
        flaser(3.0, [1.0, float("nan"), -2.0] + [1.0] * 177),
        flaser(2.5, [1.0] * 180),  # earlier than the previous line
        odom(4.0, 0.0, float("nan"), 0.0),
        "ODOM 1 2",
        flaser(5.0, [1.0] * 180),
    ]
    reader = open_log(write_log(tmp_path, lines))
    _, scans = split(list(reader))
    assert [s.stamp for s in scans] == [1.0, 3.0, 5.0]
    assert np.isnan(scans[1].ranges[1:3]).all() and not scans[1].valid_mask()[1:3].any()
    assert reader.stats == {
        "scans": 3,
        "unknown record": 1,
        "truncated line": 2,
        "garbage line": 3,
        "bad range values": 1,
        "non-monotonic timestamp": 1,
    }


def test_gzip_log_reads_like_plain(tmp_path):
    lines = [odom(1.0, 0, 0, 0), flaser(1.0, [1.5] * 180), odom(2.0, 1, 0, 0), flaser(2.0, [2.5] * 180)]
    plain = write_log(tmp_path, lines)
    packed = tmp_path / "log.clf.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    a, b = list(open_log(plain)), list(open_log(packed))
    assert len(a) == len(b) == 4
    assert all(x.stamp == y.stamp for x, y in zip(a, b))
    assert np.array_equal(a[1].ranges, b[1].ranges)


def test_cut_gzip_stream_keeps_what_was_read(tmp_path):
    lines = [flaser(float(t), [1.0 + t % 3] * 361, (t, 0, 0)) for t in range(200)]
    data = gzip.compress(("\n".join(lines) + "\n").encode())
    path = tmp_path / "cut.clf.gz"
    path.write_bytes(data[: len(data) // 2])
    reader = open_log(path)
    _, scans = split(list(reader))
    assert 0 < len(scans) < 200
    assert reader.stats["truncated file"] == 1


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"", "empty file"),
        (b"# only a comment\n\n", "empty log"),
        (b"\x00\x01\x02 binary \xff\xfe\n", "not a CARMEN laser log"),
        (b"ODOM 0 0 0 0 0 0 1 h 1\n", "not a CARMEN laser log"),
    ],
)
def test_unreadable_logs_raise_one_line_errors(tmp_path, content, expected):
    path = tmp_path / "bad.clf"
    path.write_bytes(content)
    with pytest.raises(LogError, match=expected) as info:
        open_log(path)
    assert "\n" not in str(info.value)


def test_missing_file_raises_log_error(tmp_path):
    with pytest.raises(LogError, match="no such file"):
        open_log(tmp_path / "absent.clf")


_LINES = st.sampled_from(
    [
        flaser(1.0, [1.0] * 180),
        odom(1.0, 0.1, 0.2, 0.3),
        robotlaser(1.0, [1.0] * 5),
        rawlaser(1.0, [1.0] * 5),
        "# comment",
    ]
)


_REFUSALS = ("unknown record", "garbage line", "unused laser record", "truncated line", "non-monotonic timestamp")


def _record_lines(path: Path) -> int:
    """Lines with a first field that is not a ``#`` comment, split as a text-mode read splits them."""
    with path.open("r", errors="replace") as f:
        return sum(1 for line in f if line.split() and not line.split()[0].startswith("#"))


def test_refusal_accounting_on_a_known_log(tmp_path):
    """The bookkeeping the fuzz test checks, on a log whose counts are known by hand."""
    lines = [odom(1.0, 0, 0, 0), flaser(1.0, [1.0] * 180), "PARAM x 1", flaser(0.5, [1.0] * 180), "ODOM 1"]
    path = write_log(tmp_path, ["# comment", *lines, ""])
    reader = open_log(path)
    items = list(reader)
    assert reader.stats == {
        "odometry": 1,
        "scans": 1,
        "unknown record": 1,
        "non-monotonic timestamp": 1,
        "truncated line": 1,
    }
    assert _record_lines(path) == 5 == len(items) + 3


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    lines=st.lists(
        st.tuples(_LINES, st.integers(0, 400), st.text(max_size=8), st.floats(-5, 5)), min_size=1, max_size=12
    )
)
def test_mangled_lines_never_crash(tmp_path, lines):
    """Cut lines, inserted junk and shuffled stamps: iteration never raises, stays in order, and every
    record line is either delivered or counted under exactly one refusal reason."""
    mangled = [line.replace(" 1.0 ", f" {shift} ", 1)[:cut] + junk for line, cut, junk, shift in lines]
    path = tmp_path / "fuzz.clf"
    path.write_text("\n".join([flaser(0.0, [1.0] * 180), *mangled]) + "\n", errors="replace")
    reader = CarmenReader(path)
    items = list(reader)
    stamps = [item.stamp for item in items]
    assert stamps == sorted(stamps)
    odometry, scans = split(items)
    stats = reader.stats
    assert set(stats) <= {"odometry", "scans", "bad range values", *_REFUSALS}
    assert all(v > 0 for v in stats.values())  # a reason is listed only when it happened
    # the counters count what was delivered
    assert stats.get("scans", 0) == len(scans)
    assert stats.get("odometry", 0) == len(odometry)
    assert stats.get("bad range values", 0) == sum(bool(np.isnan(s.ranges).any()) for s in scans)
    # odometry comes from one source only: ODOM lines, or one per scan from the laser's pose fields
    if reader.odometry_source is None:
        assert odometry == []
    elif reader.odometry_source == reader.laser_record:
        assert len(odometry) == len(scans)
        assert [o.stamp for o in odometry] == [s.stamp for s in scans]
    # every record line is accounted for exactly once: delivered (a scan, or an ODOM pose) or refused
    delivered = len(scans) + (len(odometry) if reader.odometry_source == "ODOM" else 0)
    refused = sum(stats.get(reason, 0) for reason in _REFUSALS)
    assert delivered + refused == _record_lines(path)
    # the first line is a well-formed FLASER at stamp 0: read unless another laser kind outnumbers it
    if reader.laser_record == "FLASER":
        assert scans and scans[0].stamp == 0.0


def _shared(name: str) -> Path:
    path = DATA / name
    if not path.exists():
        pytest.skip(f"shared data file {name} not present (../shared/data)")
    return path


def test_mit_csail_log():
    reader = open_log(_shared("mit-csail.clf"))
    assert reader.has_odometry
    odometry, scans = split(list(reader))
    assert len(scans) == len(odometry) == 1988
    assert all(len(s.ranges) == 361 for s in scans)
    assert scans[0].angle_increment == pytest.approx(math.radians(0.5))
    assert not any(s.valid_mask()[s.ranges >= 81.0].any() for s in scans)  # 81.91 = no return
    assert scans[-1].stamp - scans[0].stamp == pytest.approx(424, abs=1)
    travelled = sum(a.pose.distance(b.pose) for a, b in zip(odometry, odometry[1:]))
    assert travelled == pytest.approx(374, rel=0.05)
    assert set(reader.stats) == {"scans", "odometry"}


def test_intel_semisynth_log():
    reader = open_log(_shared("intel-semisynth.clf"))
    odometry, scans = split(list(reader))
    assert len(scans) == len(odometry) == 910
    assert all(len(s.ranges) == 180 for s in scans)
    assert scans[0].angle_increment == pytest.approx(math.radians(1.0))
    assert odometry[1].stamp == 1001.0
    assert xyt(odometry[1].pose) == pytest.approx((0.102448, -0.033054, -0.579466))
