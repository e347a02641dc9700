"""All thesis runs (6 scenarios × 10 seeds) with N workers: wall time, real-time factor, where the time goes.

Run: ``python benchmarks/bench_sim.py [--workers 2] [--seeds 1-10] [--out /tmp/bench_sim] [--profile-steps 1000]``.

Prints the total wall time against the 15-minute budget, per scenario the mean
wall and CPU seconds per run and the real-time factor (simulated seconds per
wall second; the thesis' ARGoS + ROS setup ran in real time, about 5.8 h for
the 60 runs), then a cProfile of one shortened thesis-6 run split into the
pipeline's parts. On a shared machine compare the CPU column: wall time also
counts the other processes.

Compare mode: ``python benchmarks/bench_sim.py --compare REV [--subset thesis-1:1,thesis-6:1] [--steps 1000]
[--rounds 3]`` checks REV out into a temporary detached worktree and runs the
same subset (scenario:seed, shortened to ``--steps``; 0 = full length) in
REV's tree and in this one, each run a child process with ``PYTHONPATH`` on its
tree, alternating which tree goes first in each of the rounds so machine noise
hits both. It prints each run's child CPU seconds (``getrusage`` of the
children: the interpreter's start, imports and the run's files included, other
processes not), the CPU seconds in ``sim.runner.run`` alone and in writing the
run's files (maps, figures, trajectories: what every job of a batch writes after
its run), the speed-up baseline/current
per round (median and range), and whether both trees measured the same run:
protocol counts, keyframes and loop closures exactly, ATE and map coverage to
the last digit or by how much they differ. Figures: docs/speed.md.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
import signal
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

from sim.batch import Job, parse_seeds, run_batch
from sim.runner import run
from sim.scenario import load_scenario
from worktree import CURRENT, checkout, require_imported_from, round_order

SCENARIOS = tuple(f"thesis-{i}" for i in range(1, 7))
BUDGET_S = 15 * 60
#: pipeline parts, as (file suffix, function) whose cumulative time is that part
PARTS = {
    "world: lidar ray casting": ("sim/lidar.py", "sweep"),
    "world: everything": ("sim/world.py", "step"),
    "SLAM: per scan (all)": ("graphslam/slam.py", "add_scan"),
    "SLAM: ICP (KISS-ICP calls)": ("graphslam/registration.py", "refine"),
    "SLAM: information matrices": ("graphslam/registration.py", "information"),
    "SLAM: loop closures": ("graphslam/slam.py", "_close_loops"),
    "SLAM: iSAM2 updates": ("graphslam/backend.py", "update"),
    "local map refresh": ("node/swarm_node.py", "refresh_local_map"),
    "bus delivery (decode, gate)": ("exchange/transport.py", "deliver_due"),
    "pose messages received": ("exchange/agent.py", "_on_pose_bytes"),
    "map messages received": ("exchange/agent.py", "_on_map_bytes"),
    "RMSD gate": ("exchange/agent.py", "_decide"),
    "global map rebuild (merge)": ("exchange/agent.py", "_global_of"),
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


#: one run in a child process, its files written as a batch job writes them: which tree it imported, the CPU
#: seconds in run() and in writing the files, its measures reduced to what must agree
CHILD = r"""
import json, sys, tempfile, time
from sim.measures import measure
from sim.outputs import write_run
from sim.runner import run
from sim.scenario import load_scenario
import sim
name, seed, overrides = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
result = run(load_scenario(name, overrides), seed)
m = measure(result)
started = time.process_time()
with tempfile.TemporaryDirectory() as out:
    write_run(result, m, out)  # the run's files, as every job of a batch writes them
files_cpu_s = time.process_time() - started
counts, values = {}, {}
for robot, r, summary in zip(m["robots"], result.robots, (r.slam or {} for r in result.robots)):
    for key in ("received", "considered", "accepted", "rejected", "maps_sent", "blocked_steps"):
        counts[f"{robot['robot']}.{key}"] = robot[key]
    counts[f"{robot['robot']}.keyframes"] = summary.get("keyframes")
    counts[f"{robot['robot']}.loop_closures"] = (summary.get("loop_closures") or {}).get("accepted")
    values[f"{robot['robot']}.ate"] = robot["ate_estimate"]
    for which in ("global_vs_truth", "local_vs_truth"):
        values[f"{robot['robot']}.{which}.coverage"] = (robot[which] or {}).get("coverage")
print(json.dumps({"tree": sim.__file__, "run_cpu_s": result.cpu_time, "files_cpu_s": files_cpu_s, "counts": counts, "values": values}))
"""


def _child_run(tree: Path, name: str, seed: int, steps: int) -> dict:
    """One run with ``tree`` first on the import path; adds its CPU seconds as the kernel counted them."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    overrides = {"steps": steps} if steps else {}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run(
        [sys.executable, "-c", CHILD, name, str(seed), json.dumps(overrides)],
        env=env, cwd=tree, capture_output=True, text=True, check=False,
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{name} seed {seed} failed in {tree}: {(done.stderr.strip().splitlines() or ['?'])[-1]}")
    out = json.loads(done.stdout.strip().splitlines()[-1])
    require_imported_from(tree, out["tree"])
    out["cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return out


def _differences(base: dict, current: dict) -> list[str]:
    """What the two trees measured differently for one run (empty: the same run)."""
    diffs = [f"{k}: {v} -> {current['counts'].get(k)}" for k, v in base["counts"].items() if current["counts"].get(k) != v]
    for key, v in base["values"].items():
        w = current["values"].get(key)
        if v != w:
            diffs.append(f"{key}: {v} -> {w}" + (f" ({w - v:+.4g})" if v is not None and w is not None else ""))
    return diffs


def compare(rev: str, subset: list[tuple[str, int]], steps: int, rounds: int) -> None:
    """Run ``subset`` in ``rev``'s tree and in this one, interleaved; print CPU, speed-ups, agreement."""
    with checkout(rev) as baseline:
        trees = {"baseline": baseline, "current": CURRENT}
        cpu: dict[str, dict[tuple[str, int], list[float]]] = {t: defaultdict(list) for t in trees}
        in_run: dict[str, dict[tuple[str, int], list[float]]] = {t: defaultdict(list) for t in trees}
        files: dict[str, dict[tuple[str, int], list[float]]] = {t: defaultdict(list) for t in trees}
        results: dict[str, dict] = {}
        for r in range(rounds):
            order = round_order(r)
            for job in subset:
                for tree in order:
                    results[tree] = _child_run(trees[tree], *job, steps)
                    cpu[tree][job].append(results[tree]["cpu_s"])
                    in_run[tree][job].append(results[tree]["run_cpu_s"])
                    files[tree][job].append(results[tree]["files_cpu_s"])
                diffs = _differences(results["baseline"], results["current"]) if r == 0 else []
                print(f"round {r + 1} {job[0]} seed {job[1]}: baseline {cpu['baseline'][job][-1]:6.1f} CPU s, "
                      f"current {cpu['current'][job][-1]:6.1f} CPU s"
                      + ("" if r else ", measures " + ("identical" if not diffs else f"differ in {len(diffs)}")), flush=True)
                for line in diffs:
                    print(f"    {line}")
    length = f"{steps} steps" if steps else "full length"
    print(f"\n{rev} (baseline) vs the working tree, {len(subset)} runs of {length}, {rounds} rounds, child CPU s:")
    print(f"{'run':18s} {'baseline':>9s} {'current':>9s} {'speed-up':>9s}   (in run() alone: baseline, current, speed-up;"
          " writing the files: the same)")
    for job in subset:
        b, c = statistics.median(cpu["baseline"][job]), statistics.median(cpu["current"][job])
        rb, rc = statistics.median(in_run["baseline"][job]), statistics.median(in_run["current"][job])
        fb, fc = statistics.median(files["baseline"][job]), statistics.median(files["current"][job])
        print(f"{job[0] + ' seed ' + str(job[1]):18s} {b:9.1f} {c:9.1f} {b / c:8.2f}x   {rb:9.1f} {rc:9.1f} {rb / rc:8.2f}x"
              f"   {fb:6.2f} {fc:6.2f} {fb / fc:6.2f}x")
    for what, table in (("child CPU", cpu), ("CPU in run()", in_run), ("CPU writing the files", files)):
        ratios = [sum(table["baseline"][j][r] for j in subset) / sum(table["current"][j][r] for j in subset) for r in range(rounds)]
        print(f"whole subset, {what}: speed-up {statistics.median(ratios):.2f}x median over rounds "
              f"(range {min(ratios):.2f}-{max(ratios):.2f}x)")


def parse_subset(text: str) -> list[tuple[str, int]]:
    """``"thesis-1:1,thesis-6:2"`` -> [(scenario, seed), ...]."""
    jobs = []
    for part in text.split(","):
        name, _, seed = part.strip().partition(":")
        if not name or not seed.isdigit():
            raise SystemExit(f"--subset: {part!r} is not SCENARIO:SEED")
        jobs.append((name, int(seed)))
    return jobs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seeds", default="1-10")
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_sim"))
    parser.add_argument("--profile-steps", type=int, default=1000, help="0 skips the profile")
    parser.add_argument("--compare", metavar="REV", help="compare mode: REV's tree against this one on --subset")
    parser.add_argument("--subset", default=",".join(f"{name}:1" for name in SCENARIOS), help="SCENARIO:SEED,...")
    parser.add_argument("--steps", type=int, default=1000, help="compare mode: steps per run (0 = full length)")
    parser.add_argument("--rounds", type=int, default=3, help="compare mode: interleaved rounds")
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda signum, _: sys.exit(128 + signum))  # a kill ends the child and the worktree too
    if args.compare:
        compare(args.compare, parse_subset(args.subset), args.steps, args.rounds)
        return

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
