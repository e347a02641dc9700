"""Is the estimate the optimum of its own graph, and how much worse does the reference fit it?

    python benchmarks/bench_optimum.py [--data ../shared/data] [--logs NAME ...]

Maps each of bench_accuracy's logs that has ground truth once (default settings, the
known initial pose), then evaluates the finished pose graph twice: at the engine's
keyframe estimates and at the reference's poses (interpolated at the keyframe stamps,
moved into the estimate's frame on keyframe 0, where the prior holds it). Per kind of
factor it prints χ² per degree of freedom (plain Gaussian, no robust kernel) at both,
then the graph's total cost (0.5 χ², loop closures behind their kernel) at both, and
what Levenberg-Marquardt reaches when started from the reference: its cost and its
largest distance from the estimate. Last, per kind of link between consecutive keyframes
(odometry, scan match), the heading and the translation error of a chain of n of them (their
motions composed) against the reference, RMS over the log, beside the random walk that their
single-link error would give: a chain that errs less than that random walk has links whose
errors cancel. (A chain's translation error also grows with its heading error, by the lever arm.)

Reading it: if LM from the reference ends where the engine ended, the estimate is
the graph's optimum, and no back-end change (kernels, GNC, more iterations) can bring
it nearer the reference; only factors that agree better with the reference can
(docs/accuracy.md, "What bounds the estimate").
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gtsam
import numpy as np

from common.types import Odometry, Pose2
from graphslam.backend import X, to_gtsam
from graphslam.odometry import OdometryBuffer
from graphslam.readers import open_log
from graphslam.slam import GraphSlam
from graphslam.trajectory import read_tum
from node.config import MapConfig

from bench_accuracy import LOGS, ground_truth

KINDS = ("odometry", "scan_match", "loop_closure")
SPANS = (1, 5, 20, 80)  # keyframes


def reference_at(gt_path: Path, stamps: list[float]) -> list[Pose2]:
    """The reference interpolated at ``stamps`` (the nearest end outside it)."""
    reference = read_tum(gt_path)
    at = OdometryBuffer(max_samples=len(reference.stamps) + 1)
    for stamp, pose in reference.pairs():
        at.add(Odometry(stamp, pose))
    return [at.pose_at(t) for t in stamps]


def values_of(poses: list[Pose2]) -> gtsam.Values:
    values = gtsam.Values()
    for k, p in enumerate(poses):
        values.insert(X(k), to_gtsam(p))
    return values


def chi2_per_dof(slam: GraphSlam, poses: list[Pose2]) -> dict[str, float]:
    """Mean χ²/dof of each kind of between-factor with the keyframes at ``poses``."""
    sums = {kind: [] for kind in KINDS}
    for c in slam.constraints:
        actual = to_gtsam(poses[c.i]).between(to_gtsam(poses[c.j]))
        e = gtsam.Pose2.Logmap(to_gtsam(c.motion).between(actual))
        sums[c.kind].append(float(e @ c.information @ e) / 3.0)
    return {kind: float(np.mean(v)) if v else float("nan") for kind, v in sums.items()}


def span_errors(slam: GraphSlam, poses: list[Pose2], kind: str) -> dict[int, tuple[float, float]]:
    """RMS heading [rad] and translation [m] error of chains of ``n`` consecutive ``kind`` links, their measured
    motions composed, against the relative pose of ``poses`` over the chain, for each n of ``SPANS`` (chains over
    keyframes without such a link are left out)."""
    links = {c.j: to_gtsam(c.motion) for c in slam.constraints if c.kind == kind and c.j == c.i + 1}
    rms = {}
    for n in SPANS:
        headings, translations = [], []
        for j in range(n, len(poses)):
            if not all(k in links for k in range(j - n + 1, j + 1)):
                continue
            chain = gtsam.Pose2()
            for k in range(j - n + 1, j + 1):
                chain = chain.compose(links[k])
            error = to_gtsam(poses[j - n]).between(to_gtsam(poses[j])).between(chain)
            headings.append(error.theta())
            translations.append(math.hypot(error.x(), error.y()))
        rms[n] = (float(np.sqrt(np.mean(np.square(headings)))), float(np.sqrt(np.mean(np.square(translations)))))
    return rms


def measure(log: Path, gt_path: Path) -> None:
    slam = GraphSlam(MapConfig().slam, Pose2(0.0, 0.0, 0.0))
    for item in open_log(log):
        if isinstance(item, Odometry):
            slam.add_odometry(item)
        else:
            slam.add_scan(item)
    slam.finish()
    estimate = slam.keyframe_poses()
    reference = reference_at(gt_path, [kf.stamp for kf in slam.keyframes])
    onto = estimate[0].compose(reference[0].inverse())
    reference = [onto.compose(p) for p in reference]
    graph, from_estimate, from_reference = slam.factor_graph(), values_of(estimate), values_of(reference)
    at_estimate, at_reference = chi2_per_dof(slam, estimate), chi2_per_dof(slam, reference)
    relaxed = gtsam.LevenbergMarquardtOptimizer(graph, from_reference, gtsam.LevenbergMarquardtParams()).optimize()
    moved = gtsam.utilities.extractPose2(relaxed)[:, :2] - np.array([(p.x, p.y) for p in estimate])
    print(f"{log.name}: {len(estimate)} keyframes")
    for kind in KINDS:
        print(f"  chi2/dof {kind:13s} at the estimate {at_estimate[kind]:7.3f}   at the reference {at_reference[kind]:7.3f}")
    print(f"  graph cost at the estimate {graph.error(from_estimate):9.1f}   at the reference {graph.error(from_reference):9.1f}")
    print(f"  LM from the reference: cost {graph.error(relaxed):9.1f}, "
          f"largest distance from the estimate {float(np.max(np.hypot(*moved.T))):.4f} m")
    for kind in ("odometry", "scan_match"):
        rms = span_errors(slam, reference, kind)
        h1, t1 = rms[1]
        headings = "  ".join(f"{n}: {np.degrees(h):5.2f} ({np.degrees(h1) * n**0.5:5.2f})" for n, (h, _) in rms.items())
        translations = "  ".join(f"{n}: {100 * t:6.2f} ({100 * t1 * n**0.5:6.2f})" for n, (_, t) in rms.items())
        print(f"  heading error of a chain of n {kind} links, deg (random walk of one link's):  {headings}")
        print(f"  translation error of a chain of n {kind} links, cm (random walk of one link's):  {translations}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[1].parent / "shared" / "data")
    parser.add_argument("--logs", nargs="*", default=list(LOGS), help="file names under --data (those without ground truth are skipped)")
    args = parser.parse_args()
    for name in args.logs:
        log, gt = args.data / name, ground_truth(args.data / name)
        if not log.exists() or not gt.exists():
            print(f"{name}: skipped ({log if not log.exists() else gt} not found)")
            continue
        measure(log, gt)


if __name__ == "__main__":
    main()
