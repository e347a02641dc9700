"""ROS 1 / ROS 2 bag reader: bags written with rosbags' writers, the shared demo bags, damage."""

from __future__ import annotations

import math
import struct
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from common.types import Odometry, Pose2, Scan
from graphslam.readers import LogError, open_log
from graphslam.readers.ros1_records import Ros1Records
from graphslam.readers.tf_chain import TfChain

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"

BEAMS = 90
SCAN_PERIOD = 0.1


class Messages:
    """Builds LaserScan, Odometry and TFMessage messages for one typestore (ROS 1 or ROS 2)."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if ros1:  # Noetic's store has no tf2_msgs
            self.store.register(
                get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
            )
        self.t = self.store.types

    def serialize(self, message) -> bytes:
        if self.ros1:
            return self.store.serialize_ros1(message, message.__msgtype__)
        return self.store.serialize_cdr(message, message.__msgtype__)

    def header(self, stamp: float, frame: str):
        time = self.t["builtin_interfaces/msg/Time"](sec=int(stamp), nanosec=round((stamp % 1) * 1e9))
        if self.ros1:
            return self.t["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame)
        return self.t["std_msgs/msg/Header"](stamp=time, frame_id=frame)

    def scan(self, stamp: float, ranges: np.ndarray):
        return self.t["sensor_msgs/msg/LaserScan"](
            header=self.header(stamp, "laser"),
            angle_min=-math.pi / 2,
            angle_max=math.pi / 2,
            angle_increment=math.pi / (BEAMS - 1),
            time_increment=0.0,
            scan_time=SCAN_PERIOD,
            range_min=0.05,
            range_max=10.0,
            ranges=np.asarray(ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )

    def _vector(self, x: float, y: float):
        return self.t["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0)

    def _quaternion(self, yaw: float):
        return self.t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def odometry(self, stamp: float, pose: Pose2):
        t = self.t
        covariance = np.zeros(36)
        return t["nav_msgs/msg/Odometry"](
            header=self.header(stamp, "odom"),
            child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=pose.x, y=pose.y, z=0.0),
                    orientation=self._quaternion(pose.theta),
                ),
                covariance=covariance,
            ),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=self._vector(0, 0), angular=self._vector(0, 0)),
                covariance=covariance,
            ),
        )

    def tf(self, stamp: float, edges: list[tuple[str, str, Pose2]]):
        transforms = [
            self.t["geometry_msgs/msg/TransformStamped"](
                header=self.header(stamp, parent),
                child_frame_id=child,
                transform=self.t["geometry_msgs/msg/Transform"](
                    translation=self._vector(pose.x, pose.y), rotation=self._quaternion(pose.theta)
                ),
            )
            for parent, child, pose in edges
        ]
        return self.t["tf2_msgs/msg/TFMessage"](transforms=transforms)


def robot_pose(i: int) -> Pose2:
    return Pose2(0.1 * i, 0.02 * i, 0.01 * i)


FOOTPRINT = Pose2(0.05, 0.0, 0.0)  # base_footprint → base_link, static


def write_bag(
    path: Path,
    ros1: bool,
    *,
    odometry: str = "topic",
    scans: int = 20,
    compression=None,
    scan_topics=("/scan",),
    odom_lead: float = 0.0,
    chunk_bytes: int | None = None,
) -> Path:
    """A bag with scans at 10 Hz and odometry at 20 Hz ("topic", "tf" or "none").

    Odometry messages are stamped ``odom_lead`` seconds later than the bag's
    receive time, scans on time, to exercise the reorder buffer.
    """
    m = Messages(ros1)
    if ros1:
        writer = Writer1(path)
    else:
        writer = Writer2(path, version=9, storage_plugin=compression or StoragePlugin.SQLITE3)
    if ros1 and compression is not None:
        writer.set_compression(compression)
    if chunk_bytes is not None:
        writer.chunk_threshold = chunk_bytes
    with writer:
        scan_connections = [
            writer.add_connection(t, "sensor_msgs/msg/LaserScan", typestore=m.store) for t in scan_topics
        ]
        if odometry == "topic":
            odom_conn = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=m.store)
        elif odometry == "tf":
            tf_conn = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=m.store)
            static_conn = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=m.store)
            static = m.tf(0.0, [("base_footprint", "base_link", FOOTPRINT)])
            writer.write(static_conn, 10 * 10**9, m.serialize(static))
        for k in range(2 * scans):
            stamp = 10.0 + 0.05 * k
            time_ns = round(stamp * 1e9)
            if odometry == "topic":
                message = m.odometry(stamp + odom_lead, robot_pose(k))
                writer.write(odom_conn, time_ns + 1, m.serialize(message))
            elif odometry == "tf":
                # odom → base_footprint such that odom → base_link is robot_pose(k)
                footprint = robot_pose(k).compose(FOOTPRINT.inverse())
                message = m.tf(stamp + odom_lead, [("odom", "base_footprint", footprint)])
                writer.write(tf_conn, time_ns + 1, m.serialize(message))
            if k % 2 == 0:
                ranges = np.full(BEAMS, 1.0 + 0.01 * k, dtype=np.float32)
                ranges[3] = np.inf
                for connection in scan_connections:
                    writer.write(connection, time_ns + 2, m.serialize(m.scan(stamp, ranges)))
    return path


def split(items):
    return [i for i in items if isinstance(i, Odometry)], [i for i in items if isinstance(i, Scan)]


def assert_pose(actual: Pose2, expected: Pose2) -> None:
    expected_xyt = (expected.x, expected.y, expected.theta)
    assert (actual.x, actual.y, actual.theta) == pytest.approx(expected_xyt, abs=1e-6)


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_scans_and_odometry_topic(tmp_path, ros1):
    path = write_bag(tmp_path / ("b.bag" if ros1 else "b2"), ros1)
    reader = open_log(path)
    assert reader.has_odometry and "/odom" in reader.description
    odometry, scans = split(list(reader))
    assert len(scans) == 20 and len(odometry) == 40
    assert_pose(odometry[7].pose, robot_pose(7))
    assert odometry[7].stamp == pytest.approx(10.35)
    scan = scans[0]
    assert len(scan.ranges) == BEAMS and scan.ranges.dtype == np.float64
    assert scan.angle_increment == pytest.approx(math.pi / (BEAMS - 1))
    assert (scan.range_min, scan.range_max) == pytest.approx((0.05, 10.0))
    assert not scan.valid_mask()[3]
    assert reader.stats == {"scans": 20, "odometry": 40}


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_odometry_from_tf_chain(tmp_path, ros1):
    path = write_bag(tmp_path / ("b.bag" if ros1 else "b2"), ros1, odometry="tf")
    reader = open_log(path)
    assert reader.has_odometry and "tf odom → base_link" in reader.description
    odometry, scans = split(list(reader))
    assert len(scans) == 20 and len(odometry) == 40
    for k in (0, 13, 39):
        assert_pose(odometry[k].pose, robot_pose(k))


def test_ros2_mcap_file(tmp_path):
    bag = write_bag(tmp_path / "m", False, compression=StoragePlugin.MCAP)
    (storage,) = bag.glob("*.mcap")
    for path in (bag, storage):
        _, scans = split(list(open_log(path)))
        assert len(scans) == 20


def test_no_odometry(tmp_path):
    reader = open_log(write_bag(tmp_path / "b.bag", True, odometry="none"))
    assert not reader.has_odometry and "no odometry" in reader.description
    assert split(list(reader))[0] == []


def test_late_stamped_odometry_is_reordered_not_dropped(tmp_path):
    """Odometry stamped 0.3 s after it was received still comes out in stamp order, none lost."""
    reader = open_log(write_bag(tmp_path / "b.bag", True, odom_lead=0.3))
    items = list(reader)
    stamps = [i.stamp for i in items]
    assert stamps == sorted(stamps)
    assert reader.stats == {"scans": 20, "odometry": 40}


def test_several_scan_topics_must_be_named(tmp_path):
    path = write_bag(tmp_path / "b.bag", True, scan_topics=("/scan_front", "/scan_rear"))
    with pytest.raises(LogError, match="/scan_front, /scan_rear"):
        open_log(path)
    reader = open_log(path, scan_topic="scan_rear")
    assert reader.description.endswith("scans on /scan_rear, odometry on /odom")
    assert len(split(list(reader))[1]) == 20
    with pytest.raises(LogError, match="no LaserScan topic '/nope'"):
        open_log(path, scan_topic="/nope")


@pytest.mark.parametrize("compression", [None, Writer1.CompressionFormat.BZ2, Writer1.CompressionFormat.LZ4])
def test_record_walker_reads_chunks(tmp_path, compression):
    path = write_bag(tmp_path / "b.bag", True, compression=compression)
    records = Ros1Records(path)
    assert records.topics == {"/scan": "sensor_msgs/msg/LaserScan", "/odom": "nav_msgs/msg/Odometry"}
    messages = list(records.messages({"/scan"}, stats := Counter()))
    assert len(messages) == 20 and not stats
    assert np.allclose(messages[-1][2].ranges[:3], 1.38)


def test_bag_with_damaged_index_is_read_record_by_record(tmp_path):
    """The index-record length the shared matcher bag gets wrong, made wrong on purpose."""
    path = write_bag(tmp_path / "b.bag", True, odometry="none")
    data = bytearray(path.read_bytes())
    record = data.find(b"\x04\x00\x00\x00op=\x04") - 4  # an index record: header length, fields
    (header_length,) = struct.unpack_from("<I", data, record)
    length_at = record + 4 + header_length  # the data length follows the header
    (length,) = struct.unpack_from("<I", data, length_at)
    struct.pack_into("<I", data, length_at, length + 8)
    path.write_bytes(bytes(data))
    reader = open_log(path)
    assert "record by record" in reader.description
    assert len(split(list(reader))[1]) == 20
    assert reader.stats["damaged index record"] == 1


def test_cut_bag_keeps_what_was_read(tmp_path):
    path = write_bag(tmp_path / "b.bag", True, odometry="none", scans=200, chunk_bytes=8000)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    reader = open_log(path)
    assert "record by record" in reader.description  # no index at the end any more
    scans = split(list(reader))[1]
    assert 50 < len(scans) < 100
    assert reader.stats["truncated or damaged record"] == 1


def test_bag_cut_inside_its_first_chunk_raises(tmp_path):
    path = write_bag(tmp_path / "b.bag", True, odometry="none")
    path.write_bytes(path.read_bytes()[:5000])  # the 4 KiB bag header, then part of the first chunk
    with pytest.raises(LogError, match="cut short or damaged"):
        open_log(path)


def test_negative_ranges_become_nan(tmp_path):
    m = Messages(True)
    path = tmp_path / "neg.bag"
    with Writer1(path) as writer:
        conn = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=m.store)
        ranges = np.full(BEAMS, 2.0, dtype=np.float32)
        ranges[:2] = [-1.0, np.nan]
        writer.write(conn, 1, m.serialize(m.scan(5.0, ranges)))
    reader = open_log(path)
    (scan,) = list(reader)
    assert np.isnan(scan.ranges[:2]).all() and scan.stamp == 5.0
    assert reader.stats["bad range values"] == 1


def test_tf_chain_composes_only_the_wanted_pair():
    m = Messages(False)
    chain = TfChain("/odom", "base_link")
    assert chain.update(m.tf(1.0, [("map", "odom", Pose2(5, 5, 1))]).transforms) is None
    assert chain.update(m.tf(1.0, [("odom", "base_footprint", Pose2(1, 0, math.pi / 2))]).transforms) is None
    stamp, pose = chain.update(m.tf(2.0, [("base_footprint", "base_link", Pose2(0.5, 0, 0))]).transforms)
    assert stamp == 2.0
    assert_pose(pose, Pose2(1.0, 0.5, math.pi / 2))
    assert chain.update(m.tf(3.0, [("map", "odom", Pose2(0, 0, 0))]).transforms) is None


def test_tf_chain_follows_the_robots_own_namespaced_frames_only():
    """REP 105 per-robot frames: for robot rvr1, rvr1/odom → rvr1/base_link is its odom → base_link."""
    m = Messages(False)
    chain = TfChain("odom", "base_link", namespace="rvr1")
    assert chain.update(m.tf(1.0, [("rvr0/odom", "rvr0/base_link", Pose2(9, 9, 0))]).transforms) is None
    stamp, pose = chain.update(m.tf(2.0, [("rvr1/odom", "rvr1/base_link", Pose2(1, 2, 0.5))]).transforms)
    assert stamp == 2.0
    assert_pose(pose, Pose2(1, 2, 0.5))


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"not a bag at all\n", "not a ROS bag"),
        (b"#ROSBAG V1.1\n" + b"\0" * 64, "format 1.1 is not supported"),
    ],
)
def test_unreadable_bags_raise_one_line_errors(tmp_path, content, expected):
    path = tmp_path / "bad.bag"
    path.write_bytes(content)
    with pytest.raises(LogError, match=expected) as info:
        open_log(path)
    assert "\n" not in str(info.value)


def test_directory_that_is_not_a_bag(tmp_path):
    with pytest.raises(LogError, match="not a ROS 2 bag"):
        open_log(tmp_path)


def _shared(name: str) -> Path:
    path = DATA / name
    if not path.exists():
        pytest.skip(f"shared data file {name} not present (../shared/data)")
    return path


def test_laser_scan_matcher_demo_bag_all_scans():
    reader = open_log(_shared("laser_scan_matcher_demo.bag"))
    assert not reader.has_odometry
    odometry, scans = split(list(reader))
    assert odometry == [] and len(scans) == 360
    assert {len(s.ranges) for s in scans} == {681}
    assert scans[0].range_max == pytest.approx(5.6)
    assert scans[-1].stamp - scans[0].stamp == pytest.approx(35.8, abs=0.1)
    assert reader.stats["scans"] == 360


def test_laser_scan_sparsifier_demo_bag_format_1_2():
    reader = open_log(_shared("laser_scan_sparsifier_demo.bag"))
    assert not reader.has_odometry and "format 1.2" in reader.description
    odometry, scans = split(list(reader))
    assert odometry == [] and len(scans) == 123
    assert {len(s.ranges) for s in scans} == {512}
    assert scans[-1].stamp - scans[0].stamp == pytest.approx(12.2, abs=0.1)
