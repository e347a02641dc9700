"""What the command line tells a user: help texts, one-line errors, warnings, progress, `config`, `eval map`."""

import json
import os
import pty
import re
import shutil
import subprocess
import sys

import pytest
import yaml
from typer.testing import CliRunner

from cli.app import app
from common.settings import load_config
from graphslam.readers import LogError
from graphslam.readers.rosbag import _select_topic
from sim.batch import Job, execute
from tests.tiny_swarm import tiny_run_file

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny simulated run and its recording, as `graphslam sim --record` writes them."""
    folder = tmp_path_factory.mktemp("run")
    execute(Job(str(tiny_run_file(folder, steps=100)), 1), folder / "out", folder / "rec")
    return folder / "out" / "tiny" / "seed-1", folder / "rec" / "tiny" / "seed-1"


def _one_error_line(result) -> str:
    assert result.exit_code == 2, result.output
    assert result.output.startswith("error: ") and result.output.count("\n") == 1, result.output
    assert "http" not in result.output and "Traceback" not in result.output
    return result.output


def test_help_keeps_brackets_and_units():
    text = runner.invoke(app, ["swarm", "--help"]).output
    assert "[x, y, theta]" in text and "close [m]" in text
    assert "[m]" in runner.invoke(app, ["map", "--help"]).output


def test_unknown_and_bad_keys_are_one_line_errors():
    assert "thesis-1: foo: Extra inputs are not permitted" in _one_error_line(runner.invoke(app, ["sim", "thesis-1", "--set", "foo=1"]))
    assert "swarm.bar" in _one_error_line(runner.invoke(app, ["sim", "thesis-1", "--set", "swarm.bar=1"]))
    text = _one_error_line(runner.invoke(app, ["sim", "thesis-1", "--set", "faults.slam_down=[rvr9]"]))
    assert "rvr9" in text and "Value error" not in text


def test_a_bad_initial_pose_and_a_misspelt_scenario_say_what_is_wrong(tmp_path):
    text = _one_error_line(runner.invoke(app, ["map", str(tmp_path / "x.clf"), "--initial-pose", "a,b,c"]))
    assert "--initial-pose" in text and "'a,b,c'" in text
    assert "did you mean 'thesis-1'?" in _one_error_line(runner.invoke(app, ["sim", "thesis1"]))


def test_the_odometry_topic_of_the_scans_namespace_is_the_obvious_match(tmp_path):
    topics = {"/rvr0/odom": "nav_msgs/msg/Odometry", "/rvr1/odom": "nav_msgs/msg/Odometry"}
    assert _select_topic(tmp_path, topics, "nav_msgs/msg/Odometry", None, "Odometry", near="/rvr1/scan") == "/rvr1/odom"
    with pytest.raises(LogError, match="several Odometry topics"):  # no namespace to go by
        _select_topic(tmp_path, topics, "nav_msgs/msg/Odometry", None, "Odometry", near="/scan")


def test_swarm_uses_the_recorded_initial_poses_and_warns_without_them(run, tmp_path):
    _, rec = run
    result = runner.invoke(app, ["swarm", str(rec / "rvr1.clf"), "--out", str(tmp_path / "a"), "--no-progress"])
    assert result.exit_code == 0 and "warning" not in result.output, result.output
    start = (tmp_path / "a" / "rvr1" / "trajectory.tum").read_text().splitlines()[1].split()
    assert [float(v) for v in start[1:3]] == pytest.approx([0.6, 0.2])  # from initial_poses.yaml
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(rec / "rvr1.clf", lone)
    result = runner.invoke(app, ["swarm", str(lone / "rvr1.clf"), "--out", str(tmp_path / "b"), "--no-progress"])
    assert result.exit_code == 0 and "warning: no initial poses" in result.output
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["initial_poses"] is None


def test_swarm_shows_progress_on_a_terminal(run, tmp_path):
    _, rec = run
    leader, follower = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-c", "from cli.app import app; app()", "swarm", str(rec / "bag"), "--out", str(tmp_path / "s")],
        stdin=follower, stdout=subprocess.DEVNULL, stderr=follower, env={**os.environ, "COLUMNS": "200"},
    )
    os.close(follower)
    shown = b""
    while True:  # read while it runs, so a full terminal buffer never blocks it; EIO once it has exited
        try:
            chunk = os.read(leader, 65536)
        except OSError:
            break
        if not chunk:
            break
        shown += chunk
    os.close(leader)
    proc.wait(timeout=60)
    assert proc.returncode == 0
    assert re.search(rb"\d+ scans of 2 robots", shown), shown[-500:]


@pytest.mark.parametrize("args", [["config"], ["config", "map"], ["config", "robot"]])
def test_config_comments_every_field_and_loads_back(args, tmp_path):
    from hardware.robot_config import RobotConfig
    from node.config import MapConfig

    text = runner.invoke(app, args).output
    lines = text.splitlines()
    keys = [i for i, line in enumerate(lines) if not line.lstrip().startswith("#")]
    assert keys and all(lines[i - 1].lstrip().startswith("# ") for i in keys), "a field without its comment"
    assert "# returns beyond this are not used for registration [m]; > 0" in text
    path = tmp_path / "c.yaml"
    path.write_text(text)
    model = RobotConfig if args[-1] == "robot" else MapConfig
    assert load_config(model, path) == model()
    assert yaml.safe_load(text) == model().model_dump(mode="json")


def test_eval_map_prints_the_simulators_own_map_measures(run):
    out, _ = run
    result = runner.invoke(app, ["eval", "map", str(out / "truth.yaml"), str(out / "rvr1" / "global_map.yaml")])
    assert result.exit_code == 0, result.output
    printed = dict(re.findall(r"^(coverage|free-cell precision|wall recall) +([0-9.]+)", result.output, re.MULTILINE))
    measured = json.loads((out / "measures.json").read_text())["robots"][1]["global_vs_truth"]
    assert float(printed["coverage"]) == pytest.approx(measured["coverage"], abs=5e-4)
    assert float(printed["free-cell precision"]) == pytest.approx(measured["free_precision"], abs=5e-4)
    assert float(printed["wall recall"]) == pytest.approx(measured["wall_recall"], abs=5e-4)
    assert "no such" in _one_error_line(runner.invoke(app, ["eval", "map", str(out / "nope.yaml"), str(out / "truth.yaml")])).lower()
