import json

import pytest
import yaml

from graphslam.trajectory import read_tum
from sim.record import Recording
from sim.replay import ReplayError, replay
from sim.runner import run
from tests.tiny_swarm import tiny_run_file, tiny_spec


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    spec = tiny_spec(folder, steps=200)
    rec = Recording(spec, folder / "rec")
    run(spec, 1, rec)
    rec.close()
    return folder


def test_swarm_replay_of_one_bag_with_per_robot_topics_exchanges_maps(recording, tmp_path):
    summary = replay([recording / "rec" / "bag"], tmp_path / "out", scenario=str(tiny_run_file(recording, steps=200)))
    robots = summary["robots"]
    assert list(robots) == ["rvr0", "rvr1"]
    assert all(r["scans"] == 200 for r in robots.values())
    assert sum(r["protocol"]["accepted"] for r in robots.values()) >= 1
    assert (tmp_path / "out" / "rvr1" / "global_map.1.pgm").exists()
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["robots"]["rvr0"]["scans"] == 200


def test_swarm_replay_of_carmen_logs_with_initial_poses(recording, tmp_path):
    logs = [recording / "rec" / "rvr0.clf", recording / "rec" / "rvr1.clf"]
    poses = yaml.safe_load((recording / "rec" / "initial_poses.yaml").read_text())
    assert poses["rvr0"] != poses["rvr1"]
    summary = replay(logs, tmp_path / "out", initial_poses=recording / "rec" / "initial_poses.yaml")
    assert sum(r["protocol"]["maps_sent"] for r in summary["robots"].values()) >= 1
    for name, pose in poses.items():  # every robot starts where the file puts it, not at the origin
        start = read_tum(tmp_path / "out" / name / "trajectory.tum").poses[0]
        assert start == pytest.approx(pose, abs=1e-6)


def test_initial_poses_for_unknown_robots_are_refused(recording, tmp_path):
    poses = tmp_path / "poses.yaml"
    poses.write_text("rvr7: [0, 0, 0]\n")
    with pytest.raises(ReplayError, match="rvr7"):
        replay([recording / "rec" / "rvr0.clf"], tmp_path / "out", initial_poses=poses)
