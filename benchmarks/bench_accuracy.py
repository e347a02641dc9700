"""Accuracy of the engine on every shared log, as the median and the worst of perturbed runs.

    python benchmarks/bench_accuracy.py [--data ../shared/data] [--runs 5] [--workers 2] [--logs NAME ...]
                                        [--set slam.KEY=VALUE ...] [--jitter 0.01] [--odometry log|truth]
                                        [--scans log|recast] [--compare REV] [--dispatch native v3]

Each log with ground truth runs ``--runs`` times, the known initial heading
perturbed by -2, -1, 0, 1, 2 × 1 mrad (a chaotic engine turns such a change into
metres; a sound one into millimetres). ``--jitter F`` also scales every
continuous ``slam`` parameter of run k by its own factor drawn uniformly from
1 ± F (seeded by k; the run at heading offset 0 keeps the defaults): a sound
engine moves by centimetres when any of them moves by 1 %.

Per run: ATE RMSE after SE(2) alignment, the relative error per step (Kümmerle
et al. 2009), χ² per degree of freedom of the scan-match factors and of the loop
closures against the ground truth (≈ 1 when their information is calibrated; the
median of a calibrated χ²(3)/3 is 0.79), loop closures accepted, rejected and wrong (more than 0.3 m or 3° off the ground truth), wall time,
real-time factor and the odometry's heading drift per metre the engine learnt (median). ``mit-csail.clf`` has no ground truth here: its figure is the
share of returns more than one cell from any wall of their own map (≤ 10 m),
≈ 0 for a consistent map.

``--odometry truth`` replaces the log's odometry by its ground truth (interpolated
at each odometry stamp): what is left of the ATE then comes from the scans, the
engine's use of them and the reference's own disagreement with them, not from
the wheels. It is a ceiling for the engine on that log, not a result.

``--scans recast`` runs every log with ground truth on its recast copy instead
(``benchmarks/recast.py``, written into ``out/recast`` and kept there for the next
run): each scan cast anew at its reference pose, so that scans and reference agree and
what is left of the ATE is the engine's own error, with the log's odometry.

``--compare REV`` runs the same jobs in REV's tree too (a temporary git
worktree) and prints both tables and the change of each median and worst: the
baseline measured on the same machine in the same command, since figures from
another machine or another day's load do not compare.

Every run is a process of its own (``--workers`` at a time), through the same
engine as ``graphslam map``. After each table comes every log's worst run and, for
the working tree's runs without ``--set``, ``--jitter`` or ``--odometry truth``, the
``graphslam map`` command that maps it again, bit for bit on the same machine, to
trace it. The output names the library versions, the CPU, numpy's SIMD extensions,
the BLAS kernels and each table's commit: the same commit can score differently
elsewhere, since a last bit that another CPU or library version rounds differently
is enough to move a chaotic run (see docs/accuracy.md, "Another machine").
``--dispatch native v3`` runs every job twice, once in the environment as it is and once
held to x86-64-v3 code paths (numpy without AVX-512, OpenBLAS's Haswell kernels),
so one machine shows some of the spread another machine would add; ``cpu`` removes
any kernel the environment pins (``OPENBLAS_CORETYPE``, ``NPY_DISABLE_CPU_FEATURES``),
for every code path the CPU offers. The output names the kernels each ran with.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import signal
import statistics
import subprocess
import sys
import threading
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import ExitStack
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info

from common.settings import deep_merge, parse_overrides
from node.config import MapConfig
from recast import ground_truth, recast
from worktree import CURRENT, checkout, require_imported_from

LOGS = (
    "intel-semisynth.clf",
    "acapulco-semisynth.clf.gz",
    "freiburg-079-semisynth.clf.gz",
    "freiburg-campus-semisynth.clf.gz",
    "infinite-corridor-semisynth.clf.gz",
    "mit-csail.clf",
)
WRONG_CLOSURE = (0.3, math.radians(3.0))  # [m, rad]

CHILD = r"""
import json, math, resource, sys, time
import gtsam
import numpy as np
from threadpoolctl import threadpool_info
import graphslam
from common.settings import load_config
from common.types import Odometry, Pose2, Scan
from graphslam.metrics import absolute_trajectory_error, relative_motion_error
from graphslam.odometry import OdometryBuffer
from graphslam.readers import open_log
from graphslam.slam import GraphSlam
from graphslam.trajectory import Trajectory, read_tum
from node.config import MapConfig
from occupancy.grid import rasterise
from occupancy.metrics import stray_returns

log, gt_path, dtheta = sys.argv[1], sys.argv[2], float(sys.argv[3])
wrong_m, wrong_rad = float(sys.argv[4]), float(sys.argv[5])
config = load_config(MapConfig, overrides=json.loads(sys.argv[6]))
truth = None
if sys.argv[7] == "truth":  # the wheels replaced by the reference, interpolated at their stamps
    reference = read_tum(gt_path)
    truth = OdometryBuffer(max_samples=len(reference.stamps) + 1)
    for stamp, pose in reference.pairs():
        truth.add(Odometry(stamp, pose))
slam = GraphSlam(config.slam, Pose2(0.0, 0.0, dtheta))
reader = open_log(log)
scans, first, last = [], None, None
started = time.perf_counter()
crash = None
try:
    for item in reader:
        if isinstance(item, Odometry):
            slam.add_odometry(item if truth is None else Odometry(item.stamp, truth.pose_at(item.stamp)))
        elif slam.add_scan(item) is not None:
            scans.append(item)
            first = item.stamp if first is None else first
            last = item.stamp
    slam.finish()
except Exception as exc:  # a crash is a result here, reported as such
    crash = f"{type(exc).__name__}: " + (str(exc).strip().splitlines() or [""])[0]
wall = time.perf_counter() - started
summary = slam.summary()
out = {"tree": graphslam.__file__, "simd": np.show_config(mode="dicts")["SIMD Extensions"]["found"],
       "blas": sorted({lib.get("architecture", "?") for lib in threadpool_info() if lib["user_api"] == "blas"}),
       "wall_s": wall, "duration_s": (last - first) if scans else 0.0, "crash": crash,
       "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
       # the online closures and those the end-of-run pass added (a tree from before it has none)
       "closures_accepted": sum(summary["loop_closures"].get(key, 0) for key in ("accepted", "added_by_final_pass")),
       "closures_rejected": summary["loop_closures"]["rejected"],
       # the odometry's heading drift the engine learnt (a tree from before it has none)
       "drift_deg_per_m": summary.get("odometry_calibration", {}).get("heading_drift_deg_per_m")}
trajectory = slam.trajectory()
estimate = Trajectory(np.array([s for s, _ in trajectory]), np.array([(p.x, p.y, p.theta) for _, p in trajectory]).reshape(-1, 3))
if gt_path != "-" and crash is None:
    gt = read_tum(gt_path)
    ate = absolute_trajectory_error(gt, estimate)
    rpe = relative_motion_error(gt, estimate)
    out.update(ate=ate.rmse, ate_max=ate.max, rpe_t=rpe.translation_mean, rpe_r_deg=math.degrees(rpe.rotation_mean))
    index = {round(float(s), 3): i for i, s in enumerate(gt.stamps)}
    kf_truth = [index.get(round(kf.stamp, 3)) for kf in slam.keyframes]
    chi2, chi2_closures, wrong = [], [], 0
    for c in slam.constraints:
        a, b = kf_truth[c.i], kf_truth[c.j]
        if a is None or b is None or c.kind == "odometry":
            continue
        truth = gtsam.Pose2(*gt.poses[a]).between(gtsam.Pose2(*gt.poses[b]))
        e = gtsam.Pose2.Logmap(gtsam.Pose2(c.motion.x, c.motion.y, c.motion.theta).between(truth))
        if c.kind == "scan_match":
            chi2.append(float(e @ c.information @ e) / 3.0)
            continue
        chi2_closures.append(float(e @ c.information @ e) / 3.0)
        wrong += int(math.hypot(e[0], e[1]) > wrong_m or abs(e[2]) > wrong_rad)
    out.update(chi2_mean=float(np.mean(chi2)) if chi2 else None, chi2_median=float(np.median(chi2)) if chi2 else None,
               chi2_closures=float(np.mean(chi2_closures)) if chi2_closures else None, closures_wrong=wrong)
elif crash is None:
    poses = [p for _, p in trajectory]
    checked = rasterise(poses, scans, config.grid.model_copy(update={"max_usable_range": 10.0}))
    out["stray"] = stray_returns(checked, poses, scans, 10.0)
print(json.dumps(out))
"""


def jittered(slam: dict, fraction: float, rng: np.random.Generator) -> dict:
    """Every float of the ``slam`` settings (nested dicts) scaled by its own factor in 1 ± ``fraction``."""
    out = {}
    for key, value in slam.items():
        if isinstance(value, dict):
            out[key] = jittered(value, fraction, rng)
        elif isinstance(value, float):
            out[key] = value * (1.0 + fraction * rng.uniform(-1.0, 1.0))
    return out


#: numeric code paths a run's process can be held to, by environment variables (None: removed): the same code
#: and log score differently where numpy's SIMD loops and OpenBLAS's kernels round differently, i.e. on another
#: machine
DISPATCH: dict[str, dict[str, str | None]] = {
    "native": {},  # the environment as it is, which may pin a kernel already (docs/accuracy.md: one machine's environment pins OpenBLAS)
    "cpu": {  # every code path this CPU offers, whatever the environment pins
        "NPY_DISABLE_CPU_FEATURES": None,
        "OPENBLAS_CORETYPE": None,
    },
    "v3": {  # as on an x86-64-v3 CPU without AVX-512: numpy's loops capped at X86_V3, OpenBLAS's Haswell kernels
        "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
        "OPENBLAS_CORETYPE": "Haswell",
    },
}


def dispatch_environment(dispatch: str) -> dict[str, str]:
    """This process's environment with ``DISPATCH[dispatch]`` applied."""
    env = dict(os.environ)
    for key, value in DISPATCH[dispatch].items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env


#: the children of the jobs running now, and whether the benchmark is being stopped (Ctrl-C, a kill)
_running: set[subprocess.Popen] = set()
_stopping = threading.Event()


def _child(argv: list[str], env: dict, cwd: Path) -> tuple[int, str, str]:
    """Run one child to its end, or until the benchmark stops it: return code, stdout, stderr."""
    if _stopping.is_set():
        return -signal.SIGTERM, "", "stopped"
    with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd) as proc:
        _running.add(proc)
        try:
            out, err = proc.communicate()
        finally:
            _running.discard(proc)
    return proc.returncode, out, err


def run_one(log: Path, dtheta: float, overrides: dict, odometry: str, tree: Path = CURRENT, dispatch: str = "native") -> dict:
    """One run in a child process with ``tree`` first on the import path and ``DISPATCH[dispatch]`` in its
    environment."""
    log = log.resolve()  # the child runs in ``tree``: ``-c`` puts its working directory first on the path
    gt = ground_truth(log)
    args = [str(log), str(gt) if gt.exists() else "-", repr(dtheta), *map(repr, WRONG_CLOSURE), json.dumps(overrides), odometry]
    env = {**dispatch_environment(dispatch), "PYTHONPATH": str(tree)}
    returncode, stdout, stderr = _child([sys.executable, "-c", CHILD, *args], env, tree)
    if returncode != 0:
        return {"crash": (stderr.strip().splitlines() or ["?"])[-1]}
    out = json.loads(stdout.strip().splitlines()[-1])
    require_imported_from(tree, out["tree"])
    held_off = set((DISPATCH[dispatch].get("NPY_DISABLE_CPU_FEATURES") or "").split()) & set(out["simd"])
    if held_off:
        raise SystemExit(f"the child ran with numpy's {' '.join(sorted(held_off))}, which --dispatch {dispatch} disables")
    return out


def commit(tree: Path) -> str:
    """``git describe`` of ``tree`` ("-dirty" when it has changes)."""
    git = subprocess.run(["git", "-C", str(tree), "describe", "--always", "--dirty"], capture_output=True, text=True)
    return git.stdout.strip() if git.returncode == 0 else "no git"


def environment() -> str:
    """What the figures were measured with besides the commit: library versions, the CPU, the SIMD
    extensions numpy dispatches to on it and the kernel of each bundled OpenBLAS. Each changes last bits, and
    the logs where loops are rare amplify them (docs/accuracy.md, "Another machine")."""
    libraries = []
    for name in ("numpy", "gtsam", "kiss-icp"):
        try:
            libraries.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            libraries.append(f"{name} ?")
    cpu = platform.processor() or platform.machine()
    try:  # the first processor's fields; a model name alone ("AMD EPYC") can hide two generations
        fields = dict(
            (key.strip(), value.strip())
            for key, _, value in (line.partition(":") for line in Path("/proc/cpuinfo").read_text().split("\n\n")[0].splitlines())
        )
        cpu = f"{fields['model name']} (family {fields['cpu family']}, model {fields['model']})"
    except (OSError, KeyError):
        pass
    simd = np.show_config(mode="dicts").get("SIMD Extensions", {}).get("found") or ["baseline only"]
    blas = [  # each wheel that bundles a BLAS: "numpy.libs" holds numpy's
        f"{Path(lib['filepath']).parent.name.removesuffix('.libs')} {lib.get('architecture', '?')}"
        for lib in threadpool_info() if lib["user_api"] == "blas"
    ]
    return (
        f"python {platform.python_version()}, {', '.join(libraries)}; {cpu}; "
        f"numpy SIMD {' '.join(simd)}; BLAS kernels {', '.join(blas) or '?'}"
    )


def _stats(runs: list[dict], key: str) -> tuple[float, float] | None:
    values = [r[key] for r in runs if r.get(key) is not None]
    return (statistics.median(values), max(values)) if values else None


def score_key(runs: list[dict]) -> str:
    """What a log's runs are judged by: the ATE, or MIT's stray returns where there is no ground truth."""
    return "ate" if any(r.get("ate") is not None for r in runs) else "stray"


def cell(runs: list[dict], key: str, fmt: str) -> str:
    s = _stats(runs, key)
    return "-" if s is None else f"{s[0]:{fmt}} / {s[1]:{fmt}}"


def print_table(by_log: dict[str, list[dict]]) -> None:
    header = ("log", "ATE m", "RPE m", "RPE deg", "chi2/dof mean", "closures chi2/dof", "closures acc", "rej", "wrong", "wall s", "x real time", "drift deg/m", "stray")
    print(" | ".join(header))
    for name, runs in by_log.items():
        crashes = [r["crash"] for r in runs if r.get("crash")]
        rtf = [r["duration_s"] / r["wall_s"] for r in runs if r.get("wall_s")]
        drift = [r["drift_deg_per_m"] for r in runs if r.get("drift_deg_per_m") is not None]
        row = [
            name.split(".")[0],
            cell(runs, "ate", ".3f"),
            cell(runs, "rpe_t", ".4f"),
            cell(runs, "rpe_r_deg", ".2f"),
            cell(runs, "chi2_mean", ".1f"),
            cell(runs, "chi2_closures", ".1f"),
            cell(runs, "closures_accepted", ".0f"),
            cell(runs, "closures_rejected", ".0f"),
            cell(runs, "closures_wrong", ".0f"),
            cell(runs, "wall_s", ".1f"),
            f"{statistics.median(rtf):.1f}" if rtf else "-",
            f"{statistics.median(drift):+.3f}" if drift else "-",  # the median only: a drift has no "worst"
            cell(runs, "stray", ".3f"),
        ]
        print(" | ".join(row) + (f"   CRASHED {len(crashes)}x: {crashes[0]}" if crashes else ""), flush=True)


def print_worst(by_log: dict[str, list[dict]], data: Path, rerunnable: bool) -> None:
    """Per log, which run was the worst and, if ``rerunnable``, the ``graphslam map`` command that gives the
    same trajectory, to trace it."""
    print("worst runs:")
    for name, runs in by_log.items():
        key = score_key(runs)
        scored = [r for r in runs if r.get(key) is not None]
        if not scored:
            continue
        worst = max(scored, key=lambda r: r[key])
        offset, dispatch = worst["offset"], worst["dispatch"]
        line = f"  {name.split('.')[0]}: {key} {worst[key]:.3f}, initial heading {1e3 * offset:+.1f} mrad, code paths {dispatch}"
        if rerunnable:
            unset = "".join(f"-u {k} " for k, v in DISPATCH[dispatch].items() if v is None)
            env = (f"env {unset}" if unset else "") + "".join(f'{k}="{v}" ' for k, v in DISPATCH[dispatch].items() if v is not None)
            line += f"\n    {env}graphslam map {(data / name).resolve()} --initial-pose 0,0,{offset!r}"
        print(line)


def print_change(baseline: dict[str, list[dict]], current: dict[str, list[dict]]) -> None:
    """Per log, how the median and the worst of the ATE (or MIT's stray returns) moved."""
    print("change, current - baseline: median / worst")
    for name, runs in current.items():
        key = score_key(runs)
        before, after = _stats(baseline[name], key), _stats(runs, key)
        change = "-" if before is None or after is None else f"{after[0] - before[0]:+.3f} / {after[1] - before[1]:+.3f}"
        print(f"{name.split('.')[0]} {'ATE m' if key == 'ate' else 'stray'}: {change}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=CURRENT / ".." / "shared" / "data")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--logs", nargs="*", default=list(LOGS), help="file names under --data")
    parser.add_argument("--set", dest="overrides", action="append", default=[], help="a MapConfig key, e.g. slam.frontend.max_range=15")
    parser.add_argument("--jitter", type=float, default=0.0, help="scale each continuous slam setting by 1 ± this, per run")
    parser.add_argument("--odometry", choices=("log", "truth"), default="log",
                        help="truth: the ground truth as odometry, the engine's ceiling (logs without ground truth are skipped)")
    parser.add_argument("--scans", choices=("log", "recast"), default="log",
                        help="recast: each scan cast anew at its reference pose, so scans and reference agree "
                        "(benchmarks/recast.py; logs without ground truth are skipped)")
    parser.add_argument("--compare", metavar="REV", help="also run every job in REV's tree (a temporary git worktree)")
    parser.add_argument("--dispatch", nargs="+", choices=list(DISPATCH), default=["native"],
                        help="run every job under each of these numeric code paths (v3: as without AVX-512)")
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda signum, _: sys.exit(128 + signum))  # a kill cleans up as Ctrl-C does
    overrides = parse_overrides(args.overrides)
    offsets = [1e-3 * (k - (args.runs - 1) / 2) for k in range(args.runs)]
    needs_truth = args.odometry == "truth" or args.scans == "recast"
    names = [n for n in args.logs if (args.data / n).exists() and (not needs_truth or ground_truth(args.data / n).exists())]
    if args.scans == "recast":
        recast_dir = Path("out/recast").resolve()
        with ProcessPoolExecutor(args.workers) as pool:
            logs = list(pool.map(recast, [args.data / n for n in names], [recast_dir] * len(names)))
        args.data, names = recast_dir, [log.name for log in logs]
    settings = [overrides] * len(offsets)
    if args.jitter:
        slam = MapConfig.model_validate(overrides).slam.model_dump()
        settings = [overrides if d == 0.0 else deep_merge(overrides, {"slam": jittered(slam, args.jitter, np.random.default_rng(k))})
                    for k, d in enumerate(offsets)]
    jobs = [(name, d, o, v) for name in names for d, o in zip(offsets, settings) for v in args.dispatch]
    with ExitStack() as stack:
        trees = {"current": CURRENT}
        if args.compare:
            trees = {"baseline": stack.enter_context(checkout(args.compare)), **trees}
        commits = {label: commit(tree) for label, tree in trees.items()}
        runs = [(label, job) for job in jobs for label in trees]  # interleaved: load on the machine hits both
        pool = ThreadPoolExecutor(args.workers)
        try:
            results = list(pool.map(
                lambda run: run_one(args.data / run[1][0], run[1][1], run[1][2], args.odometry, trees[run[0]], run[1][3]), runs
            ))
        except BaseException:  # Ctrl-C or a kill: drop the jobs not started, end the running ones, then clean up
            _stopping.set()
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in list(_running):
                proc.kill()
            raise
        finally:
            pool.shutdown()
    by_tree: dict[str, dict[str, list[dict]]] = {label: {} for label in trees}
    for (label, (name, offset, _, dispatch)), result in zip(runs, results):
        by_tree[label].setdefault(name, []).append({**result, "offset": offset, "dispatch": dispatch})

    print(environment())
    if args.overrides:
        print("settings: " + " ".join(args.overrides))
    if args.jitter:
        print(f"every continuous slam setting scaled by its own factor in 1 ± {args.jitter:g} per run (not the unperturbed one)")
    if args.odometry == "truth":
        print("odometry: the ground truth (a ceiling, not a result)")
    if args.scans == "recast":
        print(f"scans: cast anew at the reference poses (benchmarks/recast.py, in {args.data})")
    if args.dispatch != ["native"]:
        print(f"each run under the numeric code paths {', '.join(args.dispatch)} (cells over all of them)")
    for dispatch in args.dispatch:  # what the children ran with, which the environment can pin
        seen = {(" ".join(r.get("simd", [])), " ".join(r.get("blas", [])))
                for by_log in by_tree.values() for runs in by_log.values() for r in runs if r["dispatch"] == dispatch and "simd" in r}
        for simd, blas in sorted(seen):
            print(f"  {dispatch}: numpy SIMD {simd or 'baseline only'}; BLAS kernels {blas or '?'}")
    print(f"{len(offsets) * len(args.dispatch)} runs per log, initial heading offsets "
          f"{', '.join(f'{1e3 * d:+.1f}' for d in offsets)} mrad; cells are median / worst")
    for label, by_log in by_tree.items():
        print(f"\n{label}: commit {commits[label]}" if args.compare else f"commit {commits[label]}")
        print_table(by_log)
        plain = label == "current" and not (args.overrides or args.jitter or args.odometry == "truth")
        print_worst(by_log, args.data, rerunnable=plain)
    if args.compare:
        print()
        print_change(by_tree["baseline"], by_tree["current"])


if __name__ == "__main__":
    main()
