"""What `--record` costs: one scenario run without and with a recording, in one process.

Run: ``python benchmarks/bench_record.py [--scenario thesis-1] [--steps N] [--seed 1] [--out /tmp/bench_record]``.

Prints CPU and wall seconds of each run, the recording's overhead, the bag's
size and message counts per kind, and the time spent in the recorder's parts
(CDR serialisation, OccupancyGrid conversion, iSAM2 marginals). On a shared
machine compare the CPU column.
"""

from __future__ import annotations

import argparse
import shutil
import time
from collections import Counter
from pathlib import Path

from rosbags.highlevel import AnyReader

from graphslam.slam import GraphSlam
from sim import ros_messages
from sim.record import Recording
from sim.ros_messages import RosMessages
from sim.runner import run
from sim.scenario import load_scenario


class _Timed:
    """Replaces ``owner.name`` by a wrapper (a plain function, so methods still bind) adding up its CPU seconds."""

    def __init__(self, owner, name: str) -> None:
        self.owner, self.name, self.original, self.seconds = owner, name, getattr(owner, name), 0.0

        def wrapper(*args, **kwargs):
            started = time.process_time()
            try:
                return self.original(*args, **kwargs)
            finally:
                self.seconds += time.process_time() - started

        setattr(owner, name, wrapper)

    def restore(self) -> None:
        setattr(self.owner, self.name, self.original)


def _timed_run(scenario, seed: int, recorder=None) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    run(scenario, seed, recorder)
    if recorder is not None:
        recorder.close()
    return time.process_time() - cpu, time.perf_counter() - wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="thesis-1")
    parser.add_argument("--steps", type=int, default=None, help="shorten the run (default: the scenario's)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_record"))
    args = parser.parse_args()
    scenario = load_scenario(args.scenario, {"steps": args.steps} if args.steps else None)
    shutil.rmtree(args.out, ignore_errors=True)

    plain_cpu, plain_wall = _timed_run(scenario, args.seed)
    parts = [_Timed(RosMessages, "serialize"), _Timed(ros_messages, "occupancy_cells"), _Timed(GraphSlam, "pose_covariance")]
    try:
        rec_cpu, rec_wall = _timed_run(scenario, args.seed, Recording(scenario, args.out))
    finally:
        for part in parts:
            part.restore()

    bag = args.out / "bag"
    size = sum(p.stat().st_size for p in bag.iterdir())
    with AnyReader([bag]) as reader:
        counts = Counter(c.msgtype for c in reader.connections for _ in range(c.msgcount))
    print(f"{scenario.name}, {scenario.steps} steps ({scenario.duration:.0f} s simulated), {len(scenario.robots)} robots, seed {args.seed}")
    print(f"  without recording   {plain_cpu:7.2f} s CPU  {plain_wall:7.2f} s wall")
    print(f"  with --record       {rec_cpu:7.2f} s CPU  {rec_wall:7.2f} s wall   (+{100 * (rec_cpu / plain_cpu - 1):.1f} % CPU)")
    for part in parts:
        print(f"    {getattr(part.owner, '__name__', '')}.{part.name:20s} {part.seconds:6.2f} s CPU")
    print(f"  bag: {size / 2**20:.1f} MiB MCAP")
    for msgtype, n in sorted(counts.items()):
        print(f"    {msgtype:45s} {n:7d}")


if __name__ == "__main__":
    main()
