import pytest

from sim.batch import Job, parse_seeds, run_batch
from sim.scenario import ScenarioError
from tests.tiny_swarm import tiny_run_file


def test_parse_seeds():
    assert parse_seeds("1-3") == [1, 2, 3]
    assert parse_seeds("7") == [7]
    assert parse_seeds("1,4,7-8,4") == [1, 4, 7, 8]
    for bad in ("", "a", "3-1", "1-"):
        with pytest.raises(ValueError, match="seeds"):
            parse_seeds(bad)


def test_parallel_batch_gives_the_numbers_of_the_serial_one(tmp_path):
    jobs = [Job(str(tiny_run_file(tmp_path, steps=60)), seed) for seed in (1, 2)]
    progress = []
    serial = run_batch(jobs, tmp_path / "a", workers=1, on_progress=lambda i, n: progress.append((i, n)))
    parallel = run_batch(jobs, tmp_path / "b", workers=2)
    assert [m["robots"] for m in serial] == [m["robots"] for m in parallel]
    assert (1, 60) in progress and (tmp_path / "b" / "tiny" / "seed-2" / "measures.json").exists()


def test_a_bad_job_fails_before_any_run(tmp_path):
    with pytest.raises(ScenarioError, match="nobody"):
        run_batch([Job(str(tiny_run_file(tmp_path)), 1, {"faults": {"slam_down": ["nobody"]}})], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_longest_runs_start_first_and_the_results_keep_the_job_order(tmp_path):
    (tmp_path / "long").mkdir()
    short, long = tiny_run_file(tmp_path, steps=20), tiny_run_file(tmp_path / "long", steps=60)
    jobs = [Job(str(short), 1), Job(str(long), 2), Job(str(short), 3)]
    started = []
    results = run_batch(jobs, tmp_path / "out", workers=1, on_progress=lambda i, n: started.append(i) if i not in started else None)
    assert started == [1, 0, 2]  # the 60-step run first, then the others in their order
    assert [m["seed"] for m in results] == [1, 2, 3]
