"""Resumable batches: done runs are skipped, killed or unwritable runs are not taken as done, failures are reported."""

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time

from typer.testing import CliRunner

from cli.app import app
from sim.batch import Job, plan, run_batch
from sim.tables import build_tables, markdown
from tests.tiny_swarm import tiny_run_file

runner = CliRunner()


def _stamps(out):
    return {p.relative_to(out): p.stat().st_mtime_ns for p in sorted(out.rglob("measures.json"))}


def test_a_rerun_skips_the_done_runs_force_reruns_them_and_other_settings_are_other_runs(tmp_path):
    out = tmp_path / "out"
    args = ["sim", str(tiny_run_file(tmp_path, steps=40)), "--seeds", "1-2", "--out", str(out)]
    assert runner.invoke(app, args).exit_code == 0
    first, tables = _stamps(out), (out / "tables.json").read_text()
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and "2 already done" in again.output
    assert _stamps(out) == first and (out / "tables.json").read_text() == tables
    forced = runner.invoke(app, [*args, "--force"])
    assert forced.exit_code == 0 and "already done" not in forced.output
    assert all(_stamps(out)[k] > first[k] for k in first) and (out / "tables.json").read_text() == tables
    other = runner.invoke(app, [*args, "--set", "protocol.threshold=3"])  # same folders, other settings
    assert other.exit_code == 0 and "already done" not in other.output


def test_no_figures_writes_every_file_but_the_figures_and_a_rerun_asking_for_them_runs_again(tmp_path):
    out = tmp_path / "out"
    args = ["sim", str(tiny_run_file(tmp_path, steps=40)), "--seeds", "1", "--out", str(out)]
    bare = runner.invoke(app, [*args, "--no-figures"])
    assert bare.exit_code == 0, bare.output
    run = out / "tiny" / "seed-1"
    assert not (run / "figures").exists()
    assert (run / "measures.json").exists() and (run / "truth.yaml").exists() and (run / "merged_local.yaml").exists()
    assert {"map.yaml", "map.png", "trajectory.tum", "summary.json"} <= {p.name for p in (run / "rvr0").iterdir()}
    tables = (out / "tables.json").read_text()
    assert "already done" in runner.invoke(app, [*args, "--no-figures"]).output
    full = runner.invoke(app, args)  # the figures are asked for now: the run is not done
    assert full.exit_code == 0 and "already done" not in full.output
    assert (run / "figures" / "timeline.png").exists() and (run / "figures" / "truth.png").exists()
    assert (out / "tables.json").read_text() == tables  # the same run, with or without its figures
    assert "already done" in runner.invoke(app, [*args, "--no-figures"]).output  # figures on disk do no harm


def test_a_run_killed_mid_batch_is_run_again_and_the_finished_ones_are_not(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "from cli.app import app; app()", "sim", str(tiny_run_file(tmp_path, steps=300)), "--seeds", "1-3", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while not (out / "tiny" / "seed-2").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGKILL)  # seed 2 is being written: some of its files are there, not all
    proc.wait()
    done = _stamps(out)
    assert out.joinpath("tiny", "seed-1", "measures.json").relative_to(out) in done and len(done) < 3
    rerun = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"({len(done)} already done" in rerun.stdout
    after = _stamps(out)
    assert len(after) == 3 and all(after[k] == done[k] for k in done)
    (row,) = json.loads((out / "tables.json").read_text())
    assert row["seeds"] == [1, 2, 3]


def test_ctrl_c_stops_the_workers_at_once_and_leaves_nothing_done(tmp_path):
    out = tmp_path / "out"
    code = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); from cli.app import app; app()"  # as in a terminal
    cmd = [sys.executable, "-c", code, "sim", str(tiny_run_file(tmp_path, steps=8000)), "--seeds", "1-3", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(5)  # imported, planned, both workers inside a run of about 20 s
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    sent = time.monotonic()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and time.monotonic() - sent < 5, err
    assert err.startswith("error: interrupted") and err.count("\n") == 1, err
    assert not out.exists() or not _stamps(out)  # the runs were stopped before their measures


def test_a_full_disk_stops_the_batch_the_finished_runs_stay_and_a_rerun_resumes(tmp_path):
    out = tmp_path / "out"
    args = ["sim", str(tiny_run_file(tmp_path, steps=40)), "--seeds", "1-3", "--out", str(out)]
    seed2 = out / "tiny" / "seed-2"
    seed2.mkdir(parents=True)
    (seed2 / ".measures.json.partial").symlink_to("/dev/full")  # where seed 2's measures are staged: ENOSPC
    stopped = runner.invoke(app, args)
    assert stopped.exit_code == 1 and stopped.output.count("\n") == 1, stopped.output
    assert "No space left on device" in stopped.output and str(out) in stopped.output and "rerun" in stopped.output
    assert list(_stamps(out)) == [out.joinpath("tiny", "seed-1", "measures.json").relative_to(out)]
    assert (seed2 / "rvr0" / "map.yaml").exists()  # written before the disk filled up, not taken as done
    resumed = runner.invoke(app, args)
    assert resumed.exit_code == 0 and "1 already done" in resumed.output, resumed.output
    assert len(_stamps(out)) == 3


def test_a_job_that_fails_twice_is_reported_with_its_error_and_the_others_are_kept(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    good, gone = tiny_run_file(tmp_path / "a", steps=40), tiny_run_file(tmp_path / "b", steps=40)
    jobs = [Job(str(good), 1), Job(str(gone), 2)]
    plans = plan(jobs)
    gone.unlink()  # the run file vanishes after the batch was planned
    results = run_batch(jobs, tmp_path / "out", workers=2, plans=plans)
    assert results[0]["robots"] and "no built-in scenario or file" in results[1]["error"]
    (row,) = build_tables(results)
    assert row["seeds"] == [1] and row["failed"] == [{"seed": 2, "error": results[1]["error"]}]
    assert "## Failed runs" in markdown([row]) and "ScenarioError" in markdown([row])


def test_jobs_on_a_killed_worker_are_retried(tmp_path):
    jobs = [Job(str(tiny_run_file(tmp_path, steps=40)), seed) for seed in (1, 2, 3, 4)]
    killed = []

    def kill_the_workers(i, steps):
        if not killed:
            killed.extend(p.pid for p in multiprocessing.active_children())
            for pid in killed:
                os.kill(pid, signal.SIGKILL)

    results = run_batch(jobs, tmp_path / "out", workers=2, on_progress=kill_the_workers)
    assert killed and all("error" not in r for r in results)
    assert [r["robots"] for r in results] == [r["robots"] for r in run_batch(jobs, tmp_path / "serial")]
