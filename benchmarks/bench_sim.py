"""All thesis runs (6 scenarios × 10 seeds) with N workers: wall time, real-time factor, where the time goes.

Run: ``python benchmarks/bench_sim.py [--workers 2] [--seeds 1-10] [--out /tmp/bench_sim] [--profile-steps 1000]``.

Prints the total wall time against the 15-minute budget, per scenario the mean
wall and CPU seconds per run and the real-time factor (simulated seconds per
wall second; the thesis' ARGoS + ROS setup ran in real time, about 5.8 h for
the 60 runs), then a cProfile of one shortened thesis-6 run split into the
pipeline's parts. On a shared machine compare the CPU column: wall time also
counts the other processes.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from collections import defaultdict
from pathlib import Path

from sim.batch import Job, parse_seeds, run_batch
from sim.runner import run
from sim.scenario import load_scenario

SCENARIOS = tuple(f"thesis-{i}" for i in range(1, 7))
BUDGET_S = 15 * 60
#: pipeline parts, as (file suffix, function) whose cumulative time is that part
PARTS = {
    "world: lidar ray casting": ("sim/lidar.py", "sweep"),
    "world: everything": ("sim/world.py", "step"),
    "SLAM: per scan (all)": ("graphslam/slam.py", "add_scan"),
    "SLAM: ICP registration": ("graphslam/registration.py", "align"),
    "SLAM: loop closures": ("graphslam/slam.py", "_close_loops"),
    "SLAM: iSAM2 updates": ("graphslam/backend.py", "update"),
    "local map refresh": ("node/swarm_node.py", "refresh_local_map"),
    "bus delivery (decode, gate)": ("exchange/transport.py", "deliver_due"),
    "pose messages received": ("exchange/agent.py", "_on_pose_bytes"),
    "map messages received": ("exchange/agent.py", "_on_map_bytes"),
    "RMSD gate": ("exchange/agent.py", "_gate"),
    "global map rebuild (merge)": ("exchange/agent.py", "_rebuild_global"),
    "map publish (encode)": ("exchange/agent.py", "perceive"),
}


def profile(name: str, steps: int) -> None:
    scenario = load_scenario(name, {"steps": steps})
    profiler = cProfile.Profile()
    profiler.enable()
    run(scenario, 1)
    profiler.disable()
    stats = pstats.Stats(profiler).stats
    total = sum(tt for (_, _, tt, _, _) in stats.values())
    print(f"\nprofile of {name}, {steps} steps, seed 1 ({total:.1f} s under cProfile):")
    for part, (suffix, function) in PARTS.items():
        cumulative = max((ct for (path, _, fn), (_, _, _, ct, _) in stats.items() if fn == function and path.endswith(suffix)), default=0.0)
        print(f"  {part:32s} {cumulative:7.2f} s  {100 * cumulative / total:5.1f} %")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seeds", default="1-10")
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_sim"))
    parser.add_argument("--profile-steps", type=int, default=1000, help="0 skips the profile")
    args = parser.parse_args()

    jobs = [Job(name, seed) for name in SCENARIOS for seed in parse_seeds(args.seeds)]
    started = time.perf_counter()
    measures = run_batch(jobs, args.out, args.workers)
    wall = time.perf_counter() - started
    verdict = "within" if wall <= BUDGET_S else "OVER"
    print(f"{len(jobs)} runs, {args.workers} workers: {wall:.0f} s wall ({verdict} the {BUDGET_S} s budget)")
    by_scenario: dict[str, list[dict]] = defaultdict(list)
    for m in measures:
        by_scenario[m["scenario"]].append(m)
    print(f"{'scenario':10s} {'robots':>6s} {'steps':>6s} {'wall/run s':>10s} {'CPU/run s':>10s} {'real-time x':>11s}")
    for name, runs in by_scenario.items():
        n = len(runs)
        wall_run = sum(r["wall_time_s"] for r in runs) / n
        cpu_run = sum(r["cpu_time_s"] for r in runs) / n
        print(f"{name:10s} {runs[0]['robots_count']:6d} {runs[0]['steps']:6d} {wall_run:10.1f} {cpu_run:10.1f} {runs[0]['duration_s'] / wall_run:11.1f}")
    simulated = sum(m["duration_s"] for m in measures)
    cpu = sum(m["cpu_time_s"] for m in measures)
    print(f"simulated {simulated / 3600:.2f} h in {wall / 60:.1f} min wall; {cpu:.0f} CPU s in the workers "
          f"(= {cpu / args.workers / 60:.1f} min on {args.workers} free cores)")
    if args.profile_steps:
        profile("thesis-6", args.profile_steps)


if __name__ == "__main__":
    main()
