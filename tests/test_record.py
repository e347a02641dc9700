import numpy as np
import pytest

from common.types import Scan
from graphslam.readers import open_log
from node.config import MapConfig, ReaderConfig
from node.offline import map_log
from sim.record import Recording, carmen_rawlaser
from sim.runner import run
from tests.tiny_swarm import tiny_spec


def _record(tmp_path, steps=60):
    spec = tiny_spec(tmp_path, steps=steps)
    recording = Recording(spec, tmp_path / "rec")
    try:
        result = run(spec, 1, recording)
    finally:
        recording.close()
    return result, tmp_path / "rec"


def test_rawlaser_line_reads_back_with_dropped_beams_and_no_returns_unusable(tmp_path):
    scan = Scan(1.5, np.array([0.0, 1.25, np.inf, 0.5]), -np.pi, np.pi / 2, 0.12, 10.0)
    path = tmp_path / "one.clf"
    path.write_text("ODOM 0 0 0 0 0 0 1.5 sim 1.5\n" + carmen_rawlaser(scan) + "\n")
    back = [item for item in open_log(path) if isinstance(item, Scan)][0]
    assert back.stamp == 1.5
    assert (back.angle_min, back.angle_increment) == pytest.approx((-np.pi, np.pi / 2), abs=1e-8)
    assert back.valid_mask().tolist() == [False, True, False, True]
    np.testing.assert_allclose(back.ranges[[1, 3]], [1.25, 0.5])


def test_graphslam_map_replays_a_recorded_carmen_log_and_bag(tmp_path):
    _, rec = _record(tmp_path)
    pose = (-0.6, 0.0, 0.0)  # rvr0's initial pose in the tiny scenario
    summary = map_log(rec / "rvr0.clf", tmp_path / "map_clf", MapConfig(initial_pose=pose), progress=False)
    assert summary["reader"]["scans"] == 60 and summary["has_odometry"]
    bag_config = MapConfig(initial_pose=pose, reader=ReaderConfig(scan_topic="/rvr0/scan", odom_topic="/rvr0/odom"))
    summary = map_log(rec / "bag", tmp_path / "map_bag", bag_config, progress=False)
    assert summary["reader"]["scans"] == 60 and summary["reader"]["odometry"] == 60
    assert (tmp_path / "map_bag" / "map.1.pgm").exists()
    assert (rec / "initial_poses.yaml").read_text().startswith("rvr0:")
