"""Where a batch's jobs run: in this process, in a local process pool, or on a Ray cluster.

Every executor runs the same ``work(job)`` (``sim.batch.execute`` with the
batch's output settings bound) and hands back, job by job as they finish,
either the job's measures or the exception it failed with; retrying and
reporting are the batch's (``sim.batch.run_batch``). Same seeds give the same
numbers whichever executor ran them.
"""

from __future__ import annotations

import logging
import socket
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from node.live_view import LiveView

Outcome = tuple[int, Any]  # (job index, its measures or the exception it raised)


class ExecutorError(ValueError):
    """An executor that cannot start (Ray missing, a cluster address that does not answer)."""


class Executor(Protocol):
    def submit(self, index: int, job: Any) -> None: ...
    def busy(self) -> bool: ...
    def next_result(self) -> Outcome: ...
    def close(self, wait: bool = True) -> None:
        """Drop the queued jobs; ``wait``: the running ones finish (and stay valid), else they are stopped
        (and, without their measures, are not done)."""


class SerialExecutor:
    """Jobs one after another in this process, reporting every 20 steps and showing live in ``view``."""

    def __init__(self, work: Callable, on_step: Callable[[int, int], None] | None = None, view: LiveView | None = None):
        self._work, self._on_step, self._view = work, on_step, view
        self._queue: deque[tuple[int, Any]] = deque()

    def submit(self, index: int, job: Any) -> None:
        self._queue.append((index, job))

    def busy(self) -> bool:
        return bool(self._queue)

    def next_result(self) -> Outcome:
        index, job = self._queue.popleft()
        report = None if self._on_step is None else (lambda n: n % 20 == 0 and self._on_step(index, n))
        try:
            return index, self._work(job, on_step=report, view=self._view)
        except Exception as exc:  # noqa: BLE001 - any failure of a job is the batch's to retry or report
            return index, exc

    def close(self, wait: bool = True) -> None:
        self._queue.clear()


class PoolExecutor:
    """Jobs in ``workers`` local processes; a pool broken by a killed worker is replaced for the next job."""

    def __init__(self, work: Callable, workers: int):
        self._work, self._workers = work, workers
        self._pool = ProcessPoolExecutor(max_workers=workers)
        self._futures: dict[Future, int] = {}

    def submit(self, index: int, job: Any) -> None:
        try:
            future = self._pool.submit(self._work, job)
        except BrokenProcessPool:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = ProcessPoolExecutor(max_workers=self._workers)
            future = self._pool.submit(self._work, job)
        self._futures[future] = index

    def busy(self) -> bool:
        return bool(self._futures)

    def next_result(self) -> Outcome:
        done, _ = wait(self._futures, return_when=FIRST_COMPLETED)
        future = min(done, key=self._futures.__getitem__)
        index = self._futures.pop(future)
        error = future.exception()
        return index, error if error is not None else future.result()

    def close(self, wait: bool = True) -> None:
        if not wait:  # before Python 3.14 the pool has no public way to stop its workers
            for process in list((self._pool._processes or {}).values()):
                process.terminate()
        # always join the pool's manager thread (quick once the workers are gone): left running, it
        # closes its wake-up pipe while Python's exit hook still writes to it (an OSError on stderr)
        self._pool.shutdown(wait=True, cancel_futures=True)


def _call(work: Callable, job: Any) -> Any:
    return work(job)


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast on a ``[ray://]HOST:PORT`` that does not answer: Ray itself retries for minutes."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" and other forms Ray resolves itself
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ExecutorError(f"--ray-address {address}: no Ray head answers there ({exc.strerror or exc}); "
                            "start one with `ray start --head`") from None


class RayExecutor:
    """One Ray task per job on the cluster at ``address`` (None: a local Ray with ``cpus`` CPUs).

    Ray reruns a task whose worker process or node died (``max_retries=1``);
    the batch retries what still fails. Workers import this package and open
    run files and ``out`` by path: on a cluster of several machines, the
    package, the run files and ``out`` must be at the same paths on every node.
    """

    def __init__(self, work: Callable, address: str | None = None, cpus: int | None = None):
        try:
            import ray
        except ImportError:
            raise ExecutorError("--executor ray needs Ray: pip install -e '.[cluster]'") from None
        self._ray = ray
        self._owned = not ray.is_initialized()
        if self._owned:
            if address is not None:
                _check_reachable(address)
            try:
                ray.init(
                    address=address, num_cpus=None if address else cpus, include_dashboard=False,
                    logging_level=logging.WARNING, log_to_driver=False,
                )
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ExecutorError(f"Ray at {address or 'a new local instance'}: {str(exc).splitlines()[0]}") from None
        self._task = ray.remote(num_cpus=1, max_retries=1)(_call)
        self._work = ray.put(work)
        self._refs: dict[Any, int] = {}

    def submit(self, index: int, job: Any) -> None:
        self._refs[self._task.remote(self._work, job)] = index

    def busy(self) -> bool:
        return bool(self._refs)

    def next_result(self) -> Outcome:
        (ref,), _ = self._ray.wait(list(self._refs), num_returns=1)
        index = self._refs.pop(ref)
        try:
            return index, self._ray.get(ref)
        except self._ray.exceptions.RayTaskError as exc:  # the job raised: hand back its own exception
            return index, exc.cause if isinstance(exc.cause, BaseException) else exc
        except self._ray.exceptions.RayError as exc:  # its worker or node died, also after Ray's retry
            return index, exc

    def close(self, wait: bool = True) -> None:
        for ref in self._refs:
            self._ray.cancel(ref, force=not wait)
        self._refs.clear()
        if self._owned:
            self._ray.shutdown()
