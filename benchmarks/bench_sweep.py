"""A sweep on the local process pool and on a local Ray: wall times, a resumed rerun, identical tables.

Run: ``python benchmarks/bench_sweep.py [--scenarios thesis-1 thesis-4] [--seeds 1-3]
[--sweep protocol.threshold=2,4,8,16] [--workers 2] [--out /tmp/bench_sweep]``.

Runs ``graphslam sim SCENARIOS --seeds S --sweep ... --workers N`` with the
local executor into ``OUT/local`` and with ``--executor ray`` (a local Ray of
N CPUs) into ``OUT/ray``, each from an empty folder, then the local command
again (every run already done: what resuming costs). It prints the wall time
of each and whether the two ``tables.json`` are byte-identical (they must be:
same seeds, same numbers). On a shared machine the wall times also count the
other processes.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path


def timed(command: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["thesis-1", "thesis-4"])
    parser.add_argument("--seeds", default="1-3")
    parser.add_argument("--sweep", action="append", default=None, help="KEY=V1,V2,... (repeatable)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_sweep"))
    args = parser.parse_args()
    sweeps = args.sweep or ["protocol.threshold=2,4,8,16"]
    command = [sys.executable, "-c", "from cli.app import app; app()", "sim", *args.scenarios, "--seeds", args.seeds,
               *[a for s in sweeps for a in ("--sweep", s)], "--workers", str(args.workers), "--no-progress"]
    shutil.rmtree(args.out, ignore_errors=True)
    local = timed([*command, "--out", str(args.out / "local")])
    ray = timed([*command, "--executor", "ray", "--out", str(args.out / "ray")])
    resumed = timed([*command, "--out", str(args.out / "local")])
    same = (args.out / "local" / "tables.json").read_bytes() == (args.out / "ray" / "tables.json").read_bytes()
    runs = len(list((args.out / "local").rglob("measures.json")))
    print(f"{runs} runs, {args.workers} workers: local {local:.0f} s wall, ray {ray:.0f} s wall, "
          f"rerun with every run done {resumed:.1f} s; tables.json identical: {same}")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
