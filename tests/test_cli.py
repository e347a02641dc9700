"""`graphslam map`, `config` and `eval traj` end to end on a short synthetic CARMEN log."""

import json

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cli.app import app
from graphslam.trajectory import read_tum
from occupancy import FREE, OCCUPIED, MapImage, fit_scale
from tests.synthetic import drifting_odometry, loop_path, write_carmen

runner = CliRunner()


@pytest.fixture(scope="module")
def mapped(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("map")
    truth = loop_path(steps=100)
    odom = drifting_odometry(truth, np.random.default_rng(3), bias=0.04, noise=0.02)
    # odometry frame starts at the origin, as a robot's does
    start_inv = odom[0].inverse()
    odom = [start_inv.compose(o) for o in odom]
    bad = {10: "FLASER 181 1.0 2.0", 20: "this is not carmen", 30: "ODOM nan 0 0 0 0 0 x test y"}
    log = tmp / "room.clf"
    write_carmen(log, truth, odom, extra_lines=bad)
    out = tmp / "out"
    pose = f"{truth[0].x},{truth[0].y},{truth[0].theta}"
    result = runner.invoke(app, ["map", str(log), "--out", str(out), "--initial-pose", pose, "--no-progress"])
    return result, out, truth


def test_map_writes_every_output(mapped):
    result, out, _ = mapped
    assert result.exit_code == 0, result.output
    for name in ("map.1.pgm", "map.yaml", "map.png", "trajectory.tum", "summary.json"):
        assert (out / name).is_file(), name
    meta = yaml.safe_load((out / "map.yaml").read_text())
    assert set(meta) == {"image", "mode", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"}


def test_map_png_is_upscaled_crisp_with_its_legend_below_the_map(mapped):
    _, out, _ = mapped
    m = MapImage.load(out / "map.yaml")
    png = cv2.imread(str(out / "map.png"))
    scale = fit_scale(m)
    assert scale > 1 and png.shape[1] == scale * m.width and max(png.shape[:2]) >= 800
    assert png.shape[0] > scale * m.height  # scale bar and legend in a band of their own
    expected = cv2.resize(m.pixels, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    drawn = (png[: scale * m.height] != expected[:, :, None]).any(axis=2)
    assert drawn.mean() < 0.1  # only the trajectory covers cells; every other pixel is its cell's grey


def test_map_is_right_where_the_room_is(mapped):
    _, out, _ = mapped
    m = MapImage.load(out / "map.yaml")
    assert m.value_at(0.0, 0.0) == FREE  # the room's middle
    assert m.value_at(5.0 - 0.02, 0.5) == OCCUPIED or m.value_at(5.0 + 0.02, 0.5) == OCCUPIED  # east wall


def test_trajectory_follows_truth(mapped):
    _, out, truth = mapped
    traj = read_tum(out / "trajectory.tum")
    assert len(traj.stamps) == len(truth)
    err = max(np.hypot(p[0] - t.x, p[1] - t.y) for p, t in zip(traj.poses, truth))
    assert err < 0.05


def test_summary_counts_skipped_lines(mapped):
    _, out, _ = mapped
    summary = json.loads((out / "summary.json").read_text())
    skipped = sum(v for k, v in summary["reader"].items() if k not in ("scans", "odometry"))
    assert skipped == 3
    assert summary["slam"]["keyframes"] > 10
    assert summary["real_time_factor"] > 0


@pytest.mark.parametrize("content", [None, ""])
def test_missing_or_empty_log_is_a_one_line_error(tmp_path, content):
    log = tmp_path / "log.clf"
    if content is not None:
        log.write_text(content)
    result = runner.invoke(app, ["map", str(log), "--out", str(tmp_path / "o"), "--no-progress"])
    assert result.exit_code != 0
    assert result.output.strip().count("\n") == 0 and result.output.startswith("error:")
    assert "Traceback" not in result.output


def test_config_round_trips_through_config_option(tmp_path, mapped):
    result = runner.invoke(app, ["config"])
    assert result.exit_code == 0
    cfg = yaml.safe_load(result.output)
    assert cfg["slam"]["loop_closure"]["enabled"] is True
    cfg["grid"]["resolution"] = 0.1
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    _, _, truth = mapped
    log = tmp_path / "short.clf"
    write_carmen(log, truth[:20], truth[:20])
    out = tmp_path / "o"
    result = runner.invoke(app, ["map", str(log), "--out", str(out), "--config", str(path), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert MapImage.load(out / "map.yaml").resolution == 0.1


def test_bad_config_key_is_reported(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("slam: {frontend: {no_such_key: 1}}\n")
    result = runner.invoke(app, ["map", str(tmp_path / "x.clf"), "--config", str(path)])
    assert result.exit_code != 0 and "no_such_key" in result.output


def test_eval_traj_reports_ate(mapped, tmp_path):
    _, out, truth = mapped
    ref = tmp_path / "ref.tum"
    from graphslam.trajectory import write_tum

    traj = read_tum(out / "trajectory.tum")
    write_tum(ref, zip(traj.stamps, truth))
    result = runner.invoke(app, ["eval", "traj", str(ref), str(out / "trajectory.tum")])
    assert result.exit_code == 0, result.output
    ate = float(result.output.split("ATE RMSE")[1].split()[0])
    assert ate < 0.05


# --- graphslam sim / graphslam swarm -------------------------------------------------
def test_sim_end_to_end_on_a_tiny_scenario_with_two_workers_and_a_recording(tmp_path):
    from tests.tiny_swarm import tiny_run_file

    run_file = tiny_run_file(tmp_path, steps=80)
    out, rec = tmp_path / "out", tmp_path / "rec"
    result = runner.invoke(app, ["sim", str(run_file), "--seeds", "1-2", "--workers", "2", "--out", str(out), "--record", str(rec)])
    assert result.exit_code == 0, result.output
    assert "Table 4.1" in result.output
    seed = out / "tiny" / "seed-2"
    for name in ("rvr0/map.yaml", "rvr0/map.png", "rvr0/global_map.1.pgm", "rvr1/trajectory.tum", "rvr1/truth.tum", "rvr0/summary.json",
                 "merged_local.yaml", "figures/merged_local.png", "measures.json"):
        assert (seed / name).exists(), name
    assert (out / "tables.md").exists() and (out / "tables.csv").exists()
    again = runner.invoke(app, ["sim", str(run_file), "--seeds", "2", "--out", str(tmp_path / "again"), "--animate"])
    first = json.loads((seed / "measures.json").read_text())
    second = json.loads((tmp_path / "again" / "tiny" / "seed-2" / "measures.json").read_text())
    assert again.exit_code == 0 and first["robots"] == second["robots"]  # same seed, same numbers (animated or not)
    figures = {p.name for p in (tmp_path / "again" / "tiny" / "seed-2" / "figures").iterdir()}
    assert {"animation.gif", "timeline.png", "truth.png", "rvr0_local_map.png", "rvr1_global_map.png"} <= figures
    swarm = runner.invoke(app, ["swarm", str(rec / "tiny" / "seed-1" / "bag"), "--scenario", str(run_file), "--out", str(tmp_path / "sw")])
    assert swarm.exit_code == 0, swarm.output
    assert "rvr1: 80 scans" in swarm.output


def test_sim_user_errors_are_one_line(tmp_path):
    for args in (["sim", "thesis-99"], ["sim", "thesis-1", "--seeds", "x"], ["sim", "thesis-1", "--set", "faults.slam_down=[rvr9]"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, args
        assert result.output.startswith("error: ") and result.output.count("\n") == 1, result.output


def test_robot_config_defaults_load_back(tmp_path):
    from common.settings import load_config
    from hardware.runtime import RobotConfig

    result = runner.invoke(app, ["config", "robot"])
    assert result.exit_code == 0
    path = tmp_path / "robot.yaml"
    path.write_text(result.output)
    assert load_config(RobotConfig, path) == RobotConfig()
    assert runner.invoke(app, ["config", "nonsense"]).exit_code == 2


def test_log_without_usable_scans_is_an_error_with_a_summary(tmp_path):
    log = tmp_path / "junk.clf"
    log.write_text("garbage\nFLASER 3 1 2\n")
    out = tmp_path / "o"
    result = runner.invoke(app, ["map", str(log), "--out", str(out), "--no-progress"])
    assert result.exit_code == 2
    assert "no usable scans" in result.output and "garbage line" in result.output
    assert json.loads((out / "summary.json").read_text())["reader"]["garbage line"] == 1
