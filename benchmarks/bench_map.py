"""`graphslam map` on the shared logs: wall time, real-time factor, peak memory, accuracy.

    python benchmarks/bench_map.py [--data ../shared/data]

Each log runs in its own process (so peak RSS is that run's alone) through the same
code path as the CLI. Targets (issue 2): mit-csail.clf ≥ 20× real time (≤ 21 s wall)
and ≤ 1 GiB peak; intel-semisynth.clf ATE RMSE ≤ 0.05 m.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
from node.config import MapConfig
from node.offline import map_log
t = time.perf_counter()
summary = map_log(sys.argv[1], sys.argv[2], MapConfig(), progress=False)
summary["process_wall_s"] = time.perf_counter() - t
summary["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(summary))
"""


def run(log: Path, out: Path) -> dict:
    done = subprocess.run([sys.executable, "-c", CHILD, str(log), str(out)], check=True, capture_output=True, text=True)
    return json.loads(done.stdout.splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
    args = parser.parse_args()
    from graphslam.metrics import absolute_trajectory_error
    from graphslam.trajectory import read_tum

    with tempfile.TemporaryDirectory() as tmp:
        for name in ("mit-csail.clf", "intel-semisynth.clf"):
            log = args.data / name
            if not log.exists():
                print(f"{name}: not found under {args.data}, skipped")
                continue
            out = Path(tmp) / name
            s = run(log, out)
            line = (
                f"{name:22s} {s['slam']['scans']:5d} scans  {s['log_duration_s']:7.1f} s of data  "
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
