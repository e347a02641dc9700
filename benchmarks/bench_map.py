"""`graphslam map` on the shared logs: wall time, real-time factor, peak memory, accuracy.

    python benchmarks/bench_map.py [--data ../shared/data]
    python benchmarks/bench_map.py --compare REV [--rounds 3]

Each log runs in its own process (so peak RSS is that run's alone) through the same
code path as the CLI. Targets (issue 2): mit-csail.clf ≥ 20× real time (≤ 21 s wall)
and ≤ 1 GiB peak; intel-semisynth.clf ATE RMSE ≤ 0.05 m.

Compare mode checks REV out into a temporary detached worktree and maps each log in
REV's tree and in this one, alternating which goes first in each round so machine
noise hits both; it prints each log's CPU seconds in ``map_log`` per tree (median
over the rounds), the speed-up baseline/current, and whether both trees wrote the
same trajectory.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from worktree import CURRENT, checkout, require_imported_from, round_order

LOGS = ("mit-csail.clf", "intel-semisynth.clf")

CHILD = r"""
import json, resource, sys, time
import node.offline
from node.config import MapConfig
from node.offline import map_log
t, cpu = time.perf_counter(), time.process_time()
summary = map_log(sys.argv[1], sys.argv[2], MapConfig(), progress=False)
summary["process_wall_s"] = time.perf_counter() - t
summary["map_cpu_s"] = time.process_time() - cpu
summary["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
summary["tree"] = node.offline.__file__
print(json.dumps(summary))
"""


def run(log: Path, out: Path, tree: Path = CURRENT) -> dict:
    """Map ``log`` into ``out`` in a child process importing ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(log.resolve()), str(out)], env=env, cwd=tree, check=True,
        capture_output=True, text=True,
    )
    summary = json.loads(done.stdout.splitlines()[-1])
    require_imported_from(tree, summary["tree"])
    summary["trajectory_sha1"] = hashlib.sha1((out / "trajectory.tum").read_bytes()).hexdigest()
    return summary


def compare(rev: str, logs: list[Path], rounds: int) -> None:
    """Map ``logs`` in ``rev``'s tree and in this one, interleaved; print CPU seconds, speed-ups, agreement."""
    with checkout(rev) as baseline, tempfile.TemporaryDirectory() as tmp:
        trees = {"baseline": baseline, "current": CURRENT}
        cpu: dict[str, dict[str, list[float]]] = {t: {log.name: [] for log in logs} for t in trees}
        same: dict[str, bool] = {}
        for r in range(rounds):
            order = round_order(r)
            for log in logs:
                runs = {tree: run(log, Path(tmp) / tree / log.name / str(r), trees[tree]) for tree in order}
                for tree, s in runs.items():
                    cpu[tree][log.name].append(s["map_cpu_s"])
                same[log.name] = runs["baseline"]["trajectory_sha1"] == runs["current"]["trajectory_sha1"]
                print(f"round {r + 1} {log.name}: baseline {cpu['baseline'][log.name][-1]:6.2f} CPU s, "
                      f"current {cpu['current'][log.name][-1]:6.2f} CPU s", flush=True)
    print(f"\n{rev} (baseline) vs the working tree, {rounds} rounds, CPU s in map_log (median):")
    for log in logs:
        b, c = statistics.median(cpu["baseline"][log.name]), statistics.median(cpu["current"][log.name])
        ratios = [x / y for x, y in zip(cpu["baseline"][log.name], cpu["current"][log.name])]
        print(f"{log.name:22s} {b:7.2f} {c:7.2f}  speed-up {b / c:.2f}x (rounds {min(ratios):.2f}-{max(ratios):.2f}x), "
              f"trajectory {'identical' if same[log.name] else 'DIFFERENT'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
    parser.add_argument("--compare", metavar="REV", help="REV's tree against this one, interleaved")
    parser.add_argument("--rounds", type=int, default=3, help="compare mode: interleaved rounds")
    args = parser.parse_args()
    present = [args.data / name for name in LOGS if (args.data / name).exists()]
    for name in sorted(set(LOGS) - {log.name for log in present}):
        print(f"{name}: not found under {args.data}, skipped")
    if args.compare:
        compare(args.compare, present, args.rounds)
        return
    from graphslam.metrics import absolute_trajectory_error
    from graphslam.trajectory import read_tum

    with tempfile.TemporaryDirectory() as tmp:
        for log in present:
            out = Path(tmp) / log.name
            s = run(log, out)
            line = (
                f"{log.name:22s} {s['slam']['scans']:5d} scans  {s['log_duration_s']:7.1f} s of data  "
                f"{s['wall_time_s']:6.2f} s wall  {s['real_time_factor']:6.1f}x real time  "
                f"peak {s['peak_rss_mib']:6.0f} MiB  {s['slam']['loop_closures']['accepted']} loop closures"
            )
            gt = log.with_suffix(".gt.tum")
            if gt.exists():
                ate = absolute_trajectory_error(read_tum(gt), read_tum(out / "trajectory.tum"))
                line += f"  ATE {ate.rmse:.4f} m"
            print(line, flush=True)


if __name__ == "__main__":
    main()
