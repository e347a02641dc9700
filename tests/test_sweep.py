"""`graphslam sim --sweep`: specs, the grid, its tables and figures, and the same tables from the local and the Ray executor."""

import csv
import json
from pathlib import Path

import cv2
import pytest
from typer.testing import CliRunner

from cli.app import app
from sim.batch import Job, plan, run_batch
from sim.outputs import sweep_label
from sim.sweep import CONFIRM_RUNS, SweepError, grid_size, parse_sweeps, point_overrides, points
from tests.tiny_swarm import tiny_run_file

runner = CliRunner()


def test_sweep_values_are_typed_like_set_and_combine_into_a_grid():
    sweeps = parse_sweeps(["protocol.threshold=2,4.5", "faults.slam_down=[rvr0],[rvr0, rvr1]"])
    assert [s.values for s in sweeps] == [(2, 4.5), (["rvr0"], ["rvr0", "rvr1"])]
    grid = points(sweeps)
    assert len(grid) == 4 and grid[1] == {"protocol.threshold": 2, "faults.slam_down": ["rvr0", "rvr1"]}
    assert point_overrides(grid[1]) == {"protocol": {"threshold": 2}, "faults": {"slam_down": ["rvr0", "rvr1"]}}
    assert grid_size(6, 3, sweeps) == 72 and points([]) == [{}]
    for bad, reason in (("protocol.threshold=", "empty"), ("=2,4", "expected KEY"), ("protocol.threshold=2,,4", "not a comma")):
        with pytest.raises(SweepError, match=reason):
            parse_sweeps([bad])
    with pytest.raises(SweepError, match="given twice"):
        parse_sweeps(["protocol.threshold=2", "protocol.threshold=4"])


def test_labels_are_readable_and_never_shared_by_distinct_values():
    assert sweep_label({"protocol.threshold": 2}) == "protocol.threshold=2"
    assert sweep_label({}) == ""
    lists = [sweep_label({"faults.slam_down": v}) for v in (["rvr0"], ["rvr0", "rvr1"], ["rvr0_"])]
    assert len(set(lists)) == 3 and all("/" not in label and "[" not in label for label in lists)
    assert sweep_label({"a": "x,b=y"}) != sweep_label({"a": "x", "b": "y"}) == "a=x,b=y"
    assert len(sweep_label({"faults.remove": {f"rvr{i}": 10 * i for i in range(30)}})) < 100


@pytest.mark.parametrize(
    ("sweep", "named"),
    [("protocol.thresold=2,4", "protocol.thresold"), ("protocol.threshold=2,high", "protocol.threshold"),
     ("protocol.threshold=", "protocol.threshold"), ("faults.slam_down=[rvr0],[rvr9]", "faults.slam_down")],
)
def test_a_bad_sweep_is_one_line_naming_the_key_before_any_run(tmp_path, sweep, named):
    out = tmp_path / "out"
    result = runner.invoke(app, ["sim", str(tiny_run_file(tmp_path, steps=40)), "--sweep", sweep, "--out", str(out)])
    assert result.exit_code == 2 and result.output.startswith("error: --sweep ") and result.output.count("\n") == 1, result.output
    assert named in result.output and not out.exists()


def test_a_grid_of_a_hundred_thousand_runs_needs_yes(tmp_path):
    out = tmp_path / "out"
    args = ["sim", str(tiny_run_file(tmp_path)), "--seeds", "1-1000", "--sweep", "protocol.threshold=" + ",".join(map(str, range(100))), "--out", str(out)]
    result = runner.invoke(app, args)  # no terminal to ask on
    assert result.exit_code == 2 and f"{CONFIRM_RUNS} runs: pass --yes" in result.output and not out.exists()


def _rows(out):
    return json.loads((out / "tables.json").read_text())


def test_a_sweep_writes_one_set_of_tables_with_the_swept_keys_as_columns(tmp_path):
    out = tmp_path / "out"
    args = ["sim", str(tiny_run_file(tmp_path, steps=60)), "--seeds", "1-2", "--sweep", "faults.drop_probability=0.0,1.0",
            "--sweep", "protocol.threshold=2,8", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    for label in ("faults.drop_probability=0.0,protocol.threshold=2", "faults.drop_probability=1.0,protocol.threshold=8"):
        for seed in (1, 2):
            assert json.loads((out / "tiny" / label / f"seed-{seed}" / "measures.json").read_text())["seed"] == seed
    rows = _rows(out)
    assert [r["sweep"] for r in rows] == [{"faults.drop_probability": d, "protocol.threshold": t} for d in (0.0, 1.0) for t in (2, 8)]
    assert all(r["seeds"] == [1, 2] and "speed" not in r for r in rows)
    kept, dropped = rows[0]["table_4_1"]["received"], rows[2]["table_4_1"]["received"]
    assert kept > 0 and dropped == 0  # the swept value reached the runs: every message lost
    (line, *_) = list(csv.DictReader((out / "tables.csv").open()))
    assert line["faults.drop_probability"] == "0.0" and line["protocol.threshold"] == "2"
    assert "| run | faults.drop_probability | protocol.threshold | seeds |" in (out / "tables.md").read_text()
    for key in ("faults.drop_probability", "protocol.threshold"):
        image = cv2.imread(str(out / "figures" / f"sweep_{key}.png"))
        assert image is not None and max(image.shape[:2]) >= 800


def test_without_a_sweep_the_layout_and_the_tables_are_as_before(tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["sim", str(tiny_run_file(tmp_path, steps=40)), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert (out / "tiny" / "seed-1" / "measures.json").exists() and not (out / "figures").exists()
    (row,) = _rows(out)
    assert "sweep" not in row and row["seeds"] == [1]


@pytest.mark.slow
def test_ray_gives_the_tables_of_the_local_pool_and_reports_a_failing_job(tmp_path):
    ray_module = pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[cluster]')")
    run_file = tiny_run_file(tmp_path, steps=60)
    common = ["sim", str(run_file), "--seeds", "1-2", "--sweep", "protocol.threshold=2,8", "--workers", "2"]
    local = runner.invoke(app, [*common, "--out", str(tmp_path / "local")])  # before Ray: a process pool must not fork Ray's threads
    ray_module.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        ray = runner.invoke(app, [*common, "--executor", "ray", "--out", str(tmp_path / "ray")])
        (tmp_path / "gone").mkdir()
        jobs = [Job(str(run_file), 3), Job(str(tiny_run_file(tmp_path / "gone", steps=60)), 4)]
        plans = plan(jobs)
        Path(jobs[1].run_file).unlink()  # the run file vanishes after the batch was planned: the Ray task fails, twice
        good, failed = run_batch(jobs, tmp_path / "failing", executor="ray", plans=plans)
    finally:
        ray_module.shutdown()
    assert local.exit_code == 0 and ray.exit_code == 0, local.output + ray.output
    assert (tmp_path / "local" / "tables.json").read_text() == (tmp_path / "ray" / "tables.json").read_text()
    assert len(_rows(tmp_path / "ray")) == 2 and (tmp_path / "ray" / "tiny" / "protocol.threshold=8" / "seed-2" / "measures.json").exists()
    assert good["seed"] == 3 and good["robots"] and failed["error"].startswith("ScenarioError: no built-in scenario or file")
