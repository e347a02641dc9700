"""Many runs (scenarios × seeds × swept settings), each writing its own files, resumable.

A worker runs one (run file, seed, overrides), measures it, writes its outputs
(and its recording) and hands back only the measures, so the parent stays
light and the tables are built from the same numbers the run directories
hold. Where the jobs run is an executor's choice (``sim.executors``: this
process, a local process pool, a Ray cluster); what happens to a job is the
same everywhere: a job whose run is on disk is skipped (``sim.resume``), one
that fails is retried once and then reported with its error, and an output
that cannot be written (a full disk) stops the batch, keeping every finished
run.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from node.live_view import LiveView
from sim.animation import FrameRecorder, frame_interval
from sim.executors import Executor, PoolExecutor, RayExecutor, SerialExecutor
from sim.measures import measure
from sim.outputs import ANIMATION, TIMELINE, run_directory, write_run
from sim.resume import finished, forget, run_key, settings_digest
from sim.runner import run
from sim.scenario import load_scenario

EXECUTORS = ("local", "ray")
#: A job is run at most this often (a retry after a failure) before it is reported failed.
MAX_ATTEMPTS = 2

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
    overrides: dict = field(default_factory=dict)  # every override, the swept values included
    sweep: dict = field(default_factory=dict)  # the swept values alone: the run's folder label and table columns


@dataclass(frozen=True)
class Plan:
    """What the parent knows of a job before it runs."""

    scenario: str  # the scenario's name
    steps: int
    digest: str  # sim.resume.settings_digest
    settings: dict  # swarm settings and faults, as the measures hold them (for a failed run's table row)
    robots: int

    @property
    def cost(self) -> int:
        """Robot-steps: what a run's time grows with, for scheduling the longest runs first."""
        return self.steps * self.robots


class BatchStopped(RuntimeError):
    """The batch could not go on (its outputs cannot be written); every finished run stays valid."""


def execute(
    job: Job, out: Path, record: Path | None = None, on_step: Callable[[int], None] | None = None, view: LiveView | None = None,
    animate: bool = False, figures: bool = True,
) -> dict:
    """Run one job, write its files (its measures, keyed for resuming, last), return its measures; ``view``
    shows it live, ``animate`` also writes the run's animation, ``figures`` its figures (``sim.outputs.write_run``)."""
    scenario = load_scenario(job.run_file, job.overrides)
    forget(run_directory(out, scenario.name, job.seed, job.sweep))
    frames = FrameRecorder(frame_interval(scenario.duration)) if animate else None
    recorder = None
    if record is not None:
        from sim.record import Recording

        recorder = Recording(scenario, run_directory(record, scenario.name, job.seed, job.sweep))
    try:
        result = run(scenario, job.seed, recorder, on_step, frames, view=view)
    finally:
        if recorder is not None:
            recorder.close()
    measures = measure(result)
    measures["run_key"] = run_key(settings_digest(scenario), job.seed)
    if job.sweep:
        measures["sweep"] = job.sweep
    write_run(result, measures, out, frames.frames if frames is not None else None, job.sweep, figures)
    return measures


def plan(jobs: Sequence[Job]) -> list[Plan]:
    """Each job's plan; loads and validates every distinct (run file, overrides) once (raises ``ScenarioError``)."""
    plans: dict[tuple[str, str], Plan] = {}
    keys = [(job.run_file, repr(sorted(job.overrides.items()))) for job in jobs]
    for key, job in zip(keys, jobs):
        if key not in plans:
            s = load_scenario(job.run_file, job.overrides)
            settings = {"swarm": s.swarm.model_dump(), "faults": s.faults.model_dump()}
            plans[key] = Plan(s.name, s.steps, settings_digest(s), settings, len(s.robots))
    return [plans[key] for key in keys]


def on_disk(
    job: Job, plan: Plan, out: Path, record: Path | None = None, animate: bool = False, figures: bool = True,
) -> dict | None:
    """The measures of ``job``'s run if it is done in ``out`` with every file asked for, else None."""
    folder = run_directory(out, plan.scenario, job.seed, job.sweep)
    measures = finished(folder, run_key(plan.digest, job.seed))
    if animate and not (folder / ANIMATION).exists():
        return None
    if figures and not (folder / TIMELINE).exists():
        return None
    if record is not None and not run_directory(record, plan.scenario, job.seed, job.sweep).is_dir():
        return None
    return measures


def failed_run(job: Job, plan: Plan, error: BaseException) -> dict:
    """The record of a job that failed every attempt, in place of its measures (``sim.tables`` reports it)."""
    text = str(error).strip().splitlines()
    record = {"scenario": plan.scenario, "seed": job.seed, "settings": plan.settings, "error": f"{type(error).__name__}: {text[0] if text else ''}"}
    return {**record, "sweep": job.sweep} if job.sweep else record


def run_batch(
    jobs: Sequence[Job],
    out: Path,
    workers: int = 1,
    record: Path | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    view: LiveView | None = None,
    animate: bool = False,
    *,
    figures: bool = True,
    executor: str = "local",
    ray_address: str | None = None,
    resume: bool = False,
    plans: Sequence[Plan] | None = None,
) -> list[dict]:
    """Every job's measures (or ``failed_run`` record), in job order. ``on_progress(job_index, steps_done)``
    reports progress.

    ``resume`` takes the runs already on disk (``on_disk``) instead of running
    them again. The local executor with one worker runs the jobs in this
    process, reporting every few steps and showing live in ``view``; with more,
    or on Ray (``ray_address``, or a local Ray with ``workers`` CPUs), each job
    reports when it finishes (and ``view`` shows only that progress: worker
    processes cannot hand it their maps). ``figures=False`` writes no run's
    ``figures/`` (``sim.outputs.write_run``). ``plans`` are ``plan(jobs)``, when
    the caller has them already. Raises ``BatchStopped`` when an output cannot
    be written.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor {executor!r}: use one of {', '.join(EXECUTORS)}")
    plans = plan(jobs) if plans is None else plans  # user errors surface here, before any worker starts
    out = Path(out).absolute()  # workers may run in another folder, or on another machine
    record = None if record is None else Path(record).absolute()
    results: list[dict | None] = [None] * len(jobs)
    todo = []
    for i, job in enumerate(jobs):
        results[i] = on_disk(job, plans[i], out, record, animate, figures) if resume else None
        if results[i] is None:
            todo.append(i)
        elif on_progress is not None:
            on_progress(i, plans[i].steps)
    if not todo:
        return results  # type: ignore[return-value]
    work = functools.partial(execute, out=out, record=record, animate=animate, figures=figures)
    pool = _executor(executor, work, workers, len(todo), ray_address, on_progress, view)
    attempts = dict.fromkeys(todo, 0)
    interrupted = False
    try:
        # longest first: the short runs then fill the workers' ends, and none waits alone on a long one
        for i in sorted(todo, key=lambda i: -plans[i].cost):
            pool.submit(i, jobs[i])
        while pool.busy():
            i, outcome = pool.next_result()
            if isinstance(outcome, OSError):
                raise BatchStopped(f"cannot write the runs in {out}: {outcome}; the finished runs are kept, rerun to resume")
            if isinstance(outcome, BaseException):
                attempts[i] += 1
                if attempts[i] < MAX_ATTEMPTS:
                    pool.submit(i, jobs[i])
                    continue
                outcome = failed_run(jobs[i], plans[i], outcome)
            results[i] = outcome
            if on_progress is not None:
                on_progress(i, plans[i].steps)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        pool.close(wait=not interrupted)
    return results  # type: ignore[return-value]


def _executor(
    kind: str, work: Callable, workers: int, count: int, ray_address: str | None,
    on_progress: Callable[[int, int], None] | None, view: LiveView | None,
) -> Executor:
    """Where ``count`` jobs run: Ray, or this process for one worker or one job, else a process pool."""
    if kind == "ray":
        return RayExecutor(work, ray_address, workers if workers > 1 else None)
    if workers <= 1 or count <= 1:
        return SerialExecutor(work, on_progress, view)
    return PoolExecutor(work, workers)
