"""Hostile inputs, worst case of each class: time and peak memory to refuse or handle one.

    python benchmarks/bench_hostile.py

Each class lives in its own module beside this one (``hostile_<class>.py``) and
offers ``cases()``: ``(name, run)`` pairs, where ``run()`` handles one hostile
input the way the product does and returns a short outcome (the refusal reason,
"read 12 scans, skipped 3", ...). Every case runs in a fresh process, so its
peak memory is its own: the growth of the process' peak RSS over what it had
after importing the project. Limits (issue 10): every hostile message refused or
handled in ≤ 50 ms and ≤ 20 MB; every hostile log read or refused with ≤ 500 MB.
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
CLASSES = {  # module -> (time limit s, memory limit MiB); None = no limit stated
    "hostile_peers": (0.050, 20.0),
    "hostile_serial": (0.050, 20.0),
    "hostile_logs": (None, 500.0),
}

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, sys.argv[1])
module = __import__(sys.argv[2])
run = dict(module.cases())[sys.argv[3]]
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
outcome = run()
wall = time.perf_counter() - t
peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024
print(json.dumps({"outcome": str(outcome), "seconds": wall, "peak_mib": peak}))
"""


def measure(module: str, case: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(HERE), module, case], capture_output=True, text=True, timeout=600
    )
    if done.returncode != 0:
        return {"outcome": "CRASH: " + (done.stderr.strip().splitlines() or ["?"])[-1], "seconds": None, "peak_mib": None}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run one class (module name)")
    args = parser.parse_args()
    sys.path.insert(0, str(HERE))
    failures = 0
    print(f"{'class':15s} {'case':38s} {'ms':>8s} {'MiB':>7s}  outcome")
    for module, (time_limit, mem_limit) in CLASSES.items():
        if args.only and module != args.only:
            continue
        try:
            names = [name for name, _ in importlib.import_module(module).cases()]
        except ModuleNotFoundError:
            print(f"{module:15s} (not written yet)")
            continue
        for name in names:
            r = measure(module, name)
            over = r["seconds"] is None or (time_limit is not None and r["seconds"] > time_limit) or r["peak_mib"] > mem_limit
            failures += over
            ms = "-" if r["seconds"] is None else f"{1000 * r['seconds']:.1f}"
            mib = "-" if r["peak_mib"] is None else f"{r['peak_mib']:.1f}"
            print(f"{module[8:]:15s} {name:38s} {ms:>8s} {mib:>7s}  {'OVER ' if over else ''}{r['outcome']}")
    print(f"\n{failures} case(s) over their limits" if failures else "\nevery case within its limits")


if __name__ == "__main__":
    main()
