"""A `--record` bag read back with rosbags: MCAP storage, REP 105 frames, the tf tree, maps as
map_server publishes them, REP 117 ranges, covariances; and `graphslam map|swarm` replay it."""

from collections import defaultdict
from types import SimpleNamespace

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from cli.app import app
from occupancy.map_image import MapImage
from sim.batch import Job, execute
from tests.tiny_swarm import tiny_run_file

ROBOTS = ("rvr0", "rvr1")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A two-robot run through the same path as `graphslam sim --record`; a 1 m lidar leaves beams without return."""
    folder = tmp_path_factory.mktemp("rec")
    run_file = tiny_run_file(folder, steps=150, lidar={"range_max": 1.0})
    execute(Job(str(run_file), 1), folder / "out", folder / "rec")
    bag = folder / "rec" / "tiny" / "seed-1" / "bag"
    messages = defaultdict(list)
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        durability = {c.topic: [q.durability.name for q in c.ext.offered_qos_profiles] for c in reader.connections}
        for connection, _, raw in reader.messages():
            messages[connection.topic].append(reader.deserialize(raw, connection.msgtype))
    return SimpleNamespace(bag=bag, run=folder / "out" / "tiny" / "seed-1", types=types, durability=durability, messages=messages)


def test_the_bag_is_mcap_with_every_robots_topics(recorded):
    bag, types, messages = recorded.bag, recorded.types, recorded.messages
    assert [p.suffix for p in bag.iterdir() if p.suffix != ".yaml"] == [".mcap"]
    for robot in ROBOTS:
        assert types[f"/{robot}/scan"] == "sensor_msgs/msg/LaserScan"
        assert types[f"/{robot}/odom"] == "nav_msgs/msg/Odometry"
        assert types[f"/{robot}/map"] == types[f"/{robot}/global_map"] == "nav_msgs/msg/OccupancyGrid"
        assert types[f"/{robot}/pose"] == "geometry_msgs/msg/PoseWithCovarianceStamped"
        assert len(messages[f"/{robot}/ground_truth"]) == len(messages[f"/{robot}/odom"]) == 150
    assert types["/tf"] == types["/tf_static"] == "tf2_msgs/msg/TFMessage"
    latched = {topic for topic, kinds in recorded.durability.items() if kinds == ["TRANSIENT_LOCAL"]}
    assert latched == {"/tf_static", *(f"/{r}/{m}" for r in ROBOTS for m in ("map", "global_map"))}  # as RViz's Map display wants


def test_every_message_decodes_with_foxglove_s_own_mcap_reader(recorded):
    """Foxglove reads MCAP with these libraries: every channel must carry its ros2msg schema."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with (recorded.bag / "bag.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        decoded = defaultdict(int)
        for _, channel, _, message in reader.iter_decoded_messages():
            decoded[channel.topic] += 1
            if channel.topic == "/rvr0/map":
                assert message.header.frame_id == "map" and len(message.data) == message.info.width * message.info.height
    assert dict(decoded) == {topic: len(m) for topic, m in recorded.messages.items()}


def test_frames_follow_rep_105_and_every_scan_frame_reaches_its_odom_and_map(recorded):
    messages = recorded.messages
    parent = {}
    for topic in ("/tf_static", "/tf"):
        for message in messages[topic]:
            for t in message.transforms:
                parent[t.child_frame_id] = t.header.frame_id
    for robot in ROBOTS:
        odom = messages[f"/{robot}/odom"][0]
        assert (odom.header.frame_id, odom.child_frame_id) == (f"{robot}/odom", f"{robot}/base_link")
        scan_frames = {m.header.frame_id for m in messages[f"/{robot}/scan"]}
        assert scan_frames == {f"{robot}/laser"}
        chain, frame = [], f"{robot}/laser"
        while frame in parent and frame not in chain:
            chain.append(frame)
            frame = parent[frame]
        assert chain == [f"{robot}/laser", f"{robot}/base_link", f"{robot}/odom"] and frame == "map"
        assert messages[f"/{robot}/ground_truth"][0].header.frame_id == "map"


def _cells(grid) -> np.ndarray:
    return np.asarray(grid.data).reshape(grid.info.height, grid.info.width)


def test_the_last_local_map_is_the_pgm_as_map_server_publishes_it(recorded):
    run, messages = recorded.run, recorded.messages
    for robot in ROBOTS:
        grid = messages[f"/{robot}/map"][-1]
        image = MapImage.load(run / robot / "map.yaml")
        assert grid.header.frame_id == "map"
        assert (grid.info.width, grid.info.height) == (image.width, image.height)
        assert grid.info.resolution == pytest.approx(image.resolution)
        assert (grid.info.origin.position.x, grid.info.origin.position.y) == pytest.approx((image.origin_x, image.origin_y))
        expected = np.select([image.pixels == 254, image.pixels == 0], [0, 100], -1)[::-1]  # row 0 at the origin
        np.testing.assert_array_equal(_cells(grid), expected)


def test_the_grey_global_map_keeps_its_greys_between_free_and_occupied(recorded):
    run, messages = recorded.run, recorded.messages
    grid = messages["/rvr1/global_map"][-1]
    pixels = MapImage.load(run / "rvr1" / "global_map.yaml").pixels[::-1]
    cells = _cells(grid)
    assert set(np.unique(cells)) <= {-1, *range(101)}
    np.testing.assert_array_equal(cells[pixels == 205], -1)
    np.testing.assert_array_equal(cells[pixels >= 206], 0)
    np.testing.assert_array_equal(cells[pixels <= 89], 100)
    grey = (pixels > 89) & (pixels < 205)
    assert grey.any() and ((cells[grey] > 0) & (cells[grey] < 100)).all()
    darker = np.argsort(pixels[grey])  # darker grey = more likely occupied
    assert (np.diff(cells[grey][darker]) <= 0).all()


def test_no_return_is_plus_inf_and_a_dropped_beam_nan(recorded):
    messages = recorded.messages
    ranges = np.concatenate([m.ranges for m in messages["/rvr0/scan"]])
    assert np.isposinf(ranges).mean() > 0.1  # a 1 m lidar in a 2.4 m room
    assert np.isnan(ranges).any() and not (ranges == 0).any()
    finite = ranges[np.isfinite(ranges)]
    scan = messages["/rvr0/scan"][0]
    assert finite.min() >= scan.range_min and finite.max() < scan.range_max


def test_covariances_come_from_the_engine(recorded):
    messages = recorded.messages
    planar = np.ix_([0, 1, 5], [0, 1, 5])
    odometry = [m.pose.covariance.reshape(6, 6)[planar] for m in messages["/rvr0/odom"]]
    assert not odometry[0].any() and (np.diag(odometry[-1]) > np.diag(odometry[len(odometry) // 2])).all()
    pose = messages["/rvr0/pose"][-1].pose.covariance.reshape(6, 6)[planar]
    np.testing.assert_allclose(pose, pose.T)
    assert np.linalg.eigvalsh(pose).min() > 0
    assert messages["/rvr0/odom"][0].twist.covariance[0] == -1  # twist not measured


def test_graphslam_map_and_swarm_replay_the_recorded_bag(recorded, tmp_path):
    bag = recorded.bag
    runner = CliRunner()
    result = runner.invoke(app, ["map", str(bag), "--scan-topic", "/rvr0/scan", "--out", str(tmp_path / "map"), "--no-progress"])
    assert result.exit_code == 0, result.output  # /rvr0/odom picked by its namespace
    assert result.output.startswith("150 scans")
    result = runner.invoke(app, ["swarm", str(bag), "--out", str(tmp_path / "swarm"), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "warning" not in result.output  # initial_poses.yaml beside the bag was used
    start = (tmp_path / "swarm" / "rvr1" / "trajectory.tum").read_text().splitlines()[1].split()
    assert [float(v) for v in start[1:3]] == pytest.approx([0.6, 0.2])
    assert "rvr1: 150 scans" in result.output
