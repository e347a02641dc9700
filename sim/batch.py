"""Many runs (scenarios × seeds) in parallel worker processes, each writing its own files.

A worker runs one (run file, seed), measures it, writes its outputs (and its
recording) and hands back only the measures, so the parent stays light and
the tables are built from the same numbers the run directories hold.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from node.live_view import LiveView
from sim.animation import FrameRecorder, frame_interval
from sim.measures import measure
from sim.outputs import run_directory, write_run
from sim.runner import run
from sim.scenario import load_scenario

_SEED_RANGE = re.compile(r"^(\d+)(?:-(\d+))?$")


def parse_seeds(text: str) -> list[int]:
    """``"1-10"``, ``"3"`` or ``"1,4,7-9"`` -> sorted unique seeds."""
    seeds: set[int] = set()
    for part in text.split(","):
        match = _SEED_RANGE.match(part.strip())
        if not match:
            raise ValueError(f"seeds: {text!r} is not like 1-10, 3 or 1,4,7-9")
        lo, hi = int(match[1]), int(match[2] or match[1])
        if hi < lo:
            raise ValueError(f"seeds: empty range {part.strip()!r}")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


@dataclass(frozen=True)
class Job:
    run_file: str  # built-in scenario name or YAML path
    seed: int
    overrides: dict = field(default_factory=dict)


def execute(
    job: Job, out: Path, record: Path | None = None, on_step: Callable[[int], None] | None = None, view: LiveView | None = None,
    animate: bool = False,
) -> dict:
    """Run one job, write its files, return its measures; ``view`` shows it live, ``animate`` also writes
    the run's animation."""
    scenario = load_scenario(job.run_file, job.overrides)
    frames = FrameRecorder(frame_interval(scenario.duration)) if animate else None
    recorder = None
    if record is not None:
        from sim.record import Recording

        recorder = Recording(scenario, run_directory(record, scenario.name, job.seed))
    try:
        result = run(scenario, job.seed, recorder, on_step, frames, view=view)
    finally:
        if recorder is not None:
            recorder.close()
    measures = measure(result)
    write_run(result, measures, out, frames.frames if frames is not None else None)
    return measures


def plan(jobs: Sequence[Job]) -> list[int]:
    """Each job's step count; loads and validates every distinct run file once (raises ``ScenarioError``)."""
    steps: dict[tuple[str, str], int] = {}
    keys = [(job.run_file, repr(sorted(job.overrides.items()))) for job in jobs]
    for key, job in zip(keys, jobs):
        if key not in steps:
            steps[key] = load_scenario(job.run_file, job.overrides).steps
    return [steps[key] for key in keys]


def run_batch(
    jobs: Sequence[Job],
    out: Path,
    workers: int = 1,
    record: Path | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    view: LiveView | None = None,
    animate: bool = False,
) -> list[dict]:
    """Every job's measures, in job order. ``on_progress(job_index, steps_done)`` reports progress.

    With one worker the jobs run in this process, report every few steps and
    show live in ``view``; with more, each job reports when it finishes (and
    ``view`` shows only that progress: worker processes cannot hand it their maps).
    """
    plan(jobs)  # user errors surface here, before any worker starts
    if workers <= 1 or len(jobs) <= 1:
        results = []
        for i, job in enumerate(jobs):
            report = None if on_progress is None else (lambda n, i=i: n % 20 == 0 and on_progress(i, n))
            results.append(execute(job, out, record, report, view, animate))
            if on_progress is not None:
                on_progress(i, results[-1]["steps"])
        return results
    results: list[dict | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(execute, job, out, record, None, None, animate): i for i, job in enumerate(jobs)}
        for future in as_completed(futures):
            i = futures[future]
            results[i] = future.result()
            if on_progress is not None:
                on_progress(i, results[i]["steps"])
    return results  # type: ignore[return-value]
