import bisect
import math

import gtsam
import numpy as np
import pytest

from common.types import Odometry, Pose2, Scan
from graphslam.backend import X, to_gtsam
from graphslam.slam import GraphSlam, SlamConfig
from tests.synthetic import drifting_odometry, loop_path, scan_at, stream


def run(items, config=None, initial_pose=None):
    slam = GraphSlam(config or SlamConfig(), initial_pose=initial_pose or Pose2(0, 0, 0))
    for item in items:
        if isinstance(item, Scan):
            slam.add_scan(item)
        else:
            slam.add_odometry(item)
    slam.finish()
    return slam


def max_error(slam, truth):
    return max(p.distance(t) for (_, p), t in zip(slam.trajectory(), truth))


def test_drifted_loop_is_recovered_and_closed():
    truth = loop_path(steps=120)
    odom = drifting_odometry(truth, np.random.default_rng(1), bias=0.05, noise=0.02)
    assert max(o.distance(t) for o, t in zip(odom, truth)) > 0.5  # odometry alone is far off
    slam = run(stream(truth, odom), initial_pose=truth[0])
    assert len(slam.trajectory()) == len(truth)
    # odometry 0.5 m off, the map within 6 cm: over seven noise draws the worst pose is 3.5–5.1 cm off
    assert max_error(slam, truth) < 0.06
    assert slam.summary()["loop_closures"]["accepted"] >= 1
    assert slam.summary()["factors"]["scan_match"] > 0


def test_only_keyframe_candidates_are_registered_when_asked():
    """``register_every_scan: false``: a scan is matched only once the wheels have moved the robot a keyframe's
    distance or rotation from the last keyframe; the scans between follow the wheels from that keyframe,
    and the loop is still recovered within the 6 cm of every scan registered."""
    truth = loop_path(steps=120)
    odom = drifting_odometry(truth, np.random.default_rng(1), bias=0.05, noise=0.02)
    config = SlamConfig()
    config.frontend.register_every_scan = False
    config.odometry_calibration.enabled = False  # the wheels' motion is then the logged one
    slam = run(stream(truth, odom), config, initial_pose=truth[0])
    skipped = slam.counts["scans_not_registered"]
    assert skipped > 0.3 * len(truth) and skipped + len(slam.keyframes) <= len(truth)
    assert max_error(slam, truth) < 0.06
    assert slam.summary()["loop_closures"]["accepted"] >= 1
    wheels_at = {100.0 + i * 0.2: o for i, o in enumerate(odom)}  # the stamps of ``stream``
    kf_poses, kf_stamps = slam.keyframe_poses(), [kf.stamp for kf in slam.keyframes]
    following = 0
    for stamp, pose in slam.trajectory():
        k = bisect.bisect_right(kf_stamps, stamp) - 1
        wheels = kf_poses[k].compose(wheels_at[kf_stamps[k]].between(wheels_at[stamp]))
        following += stamp != kf_stamps[k] and pose.distance(wheels) < 1e-9
    assert following == skipped


def test_scan_matching_alone_carries_the_pose_without_odometry():
    truth = loop_path(steps=160)
    items = [i for i in stream(truth, truth) if isinstance(i, Scan)]
    slam = run(items, initial_pose=truth[0])
    assert max_error(slam, truth) < 0.1
    assert slam.counts["unconstrained_keyframes"] == 0


def test_known_initial_pose_anchors_the_map_frame():
    truth = loop_path(steps=60)
    slam = run(stream(truth, truth), initial_pose=truth[0])
    _, first = slam.trajectory()[0]
    assert first.distance(truth[0]) < 1e-6


def test_bad_scans_are_dropped_or_survived():
    truth = loop_path(steps=40)
    items = list(stream(truth, truth))
    scans = [i for i in items if isinstance(i, Scan)]
    broken = Scan(scans[5].stamp + 0.01, np.full(360, np.nan), -math.pi, 2 * math.pi / 360, 0.1, 30.0)
    late = Scan(scans[2].stamp, scans[2].ranges, -math.pi, 2 * math.pi / 360, 0.1, 30.0)
    items.insert(12, broken)
    items.insert(20, late)
    slam = GraphSlam(SlamConfig(), initial_pose=truth[0])
    dropped = 0
    for item in items:
        if isinstance(item, Odometry):
            slam.add_odometry(item)
        elif slam.add_scan(item) is None:
            dropped += 1
    assert dropped == 1 and slam.counts["scans_out_of_order"] == 1
    assert slam.counts["registration_fallbacks"] >= 1  # the all-NaN scan fell back to odometry
    assert slam.pose.distance(truth[-1]) < 0.05


@pytest.mark.parametrize("odometry_error_deg, rescued", [(15.0, False), (18.0, True)])
def test_a_fast_in_place_turn_with_odometry_degrees_off_is_recovered(odometry_error_deg, rescued):
    """A 90° in-place turn that the wheels report short: ICP recovers 15°; from 18° on it settles wrongly
    and the correlative rescue finds the turn."""
    start = Pose2(-1.0, -0.5, 0.2)
    turned = Pose2(start.x, start.y, start.theta + math.pi / 2)
    slam = GraphSlam(SlamConfig(), initial_pose=start)
    slam.add_odometry(Odometry(100.0, Pose2(0.0, 0.0, 0.0)))
    slam.add_scan(scan_at(start, 100.0))
    slam.add_odometry(Odometry(100.5, Pose2(0.0, 0.0, math.radians(90.0 - odometry_error_deg))))
    pose = slam.add_scan(scan_at(turned, 100.5))
    assert abs(math.remainder(pose.theta - turned.theta, 2 * math.pi)) < math.radians(1.0)
    assert pose.distance(turned) < 0.03
    assert slam.counts["registration_fallbacks"] == 0 and slam.keyframes[-1].in_local_map
    assert slam.counts["registration_rescues"] == int(rescued)


def test_scan_match_information_is_consistent_with_the_real_error():
    """chi² per degree of freedom of the scan-match factors against the truth: near 1 for calibrated
    information (an overconfident point-to-point Hessian gives tens)."""
    truth = loop_path(steps=120)
    odom = drifting_odometry(truth, np.random.default_rng(1), bias=0.05, noise=0.02)
    slam = run(stream(truth, odom, noise=0.01), initial_pose=truth[0])
    by_stamp = {round(100.0 + i * 0.2, 3): t for i, t in enumerate(truth)}
    chi2 = []
    for c in slam.constraints:
        if c.kind == "scan_match":
            a, b = (by_stamp[round(slam.keyframes[i].stamp, 3)] for i in (c.i, c.j))
            e = c.motion.between(a.between(b))
            r = np.array([e.x, e.y, e.theta])
            chi2.append(float(r @ c.information @ r) / 3.0)
    assert len(chi2) > 30
    assert 0.1 < np.mean(chi2) < 3.0


def test_the_same_log_gives_the_same_trajectory_bit_for_bit():
    truth = loop_path(steps=120)
    odom = drifting_odometry(truth, np.random.default_rng(3), bias=0.05, noise=0.02)
    first, again = (run(stream(truth, odom), initial_pose=truth[0]).trajectory() for _ in range(2))
    assert [(s, p.x, p.y, p.theta) for s, p in first] == [(s, p.x, p.y, p.theta) for s, p in again]


def blind_return():
    """The lidar is out for the last third of the first round: the pose comes back to the start on biased
    wheels alone. The truth and the log."""
    lap = loop_path(steps=120)
    truth = lap[:-1] + lap[:60]
    odom = drifting_odometry(truth, np.random.default_rng(1), bias=0.1, noise=0.02)
    blind = range(70, 112)  # scan indices without a usable return
    items = [i for i in stream(truth, odom) if not (isinstance(i, Scan) and round((i.stamp - 100.0) / 0.2) in blind)]
    return truth, items, blind


def test_the_end_of_run_pass_closes_the_loop_the_drifted_estimate_missed():
    """Back at the start the pose is too far off for the first keyframes after it to close a loop. Once later
    keyframes have closed it, the second look at the end finds those loops too, and every one it adds is
    right."""
    truth, items, blind = blind_return()
    runs = {}
    for final_pass in (False, True):
        config = SlamConfig()
        config.loop_closure.final_pass = final_pass
        runs[final_pass] = run(items, config, initial_pose=truth[0])
    online, both = (runs[f].constraints for f in (False, True))
    added = both[len(online):]
    assert [(c.kind, c.i, c.j) for c in both[: len(online)]] == [(c.kind, c.i, c.j) for c in online]
    assert added and all(c.kind == "loop_closure" for c in added)
    assert runs[True].summary()["loop_closures"]["added_by_final_pass"] == len(added)
    slam = runs[True]
    online_closed = {c.j for c in online if c.kind == "loop_closure"}
    back = [k for k, kf in enumerate(slam.keyframes) if kf.stamp > 100.0 + 0.2 * blind[-1]][:4]  # the first back
    assert not online_closed & set(back)
    assert {c.j for c in added} & set(back)
    at = [truth[round((kf.stamp - 100.0) / 0.2)] for kf in slam.keyframes]
    for c in added:
        e = at[c.i].between(at[c.j]).between(c.motion)
        assert math.hypot(e.x, e.y) < 0.02 and abs(e.theta) < math.radians(0.5)


def test_the_end_of_run_pass_takes_only_matches_that_agree_with_the_final_estimate():
    """The final estimate holds every loop already: a match that moves it further than
    ``final_pass_correction`` disagrees with it and is refused, however close it is by ``small_correction``."""
    truth, items, _ = blind_return()
    config = SlamConfig()
    added = run(items, config, initial_pose=truth[0]).summary()["loop_closures"]["added_by_final_pass"]
    config.loop_closure.final_pass_correction = (1e-4, 1e-4)  # tighter than any match of a real scan agrees
    assert added > 0
    assert run(items, config, initial_pose=truth[0]).summary()["loop_closures"]["added_by_final_pass"] == 0


def test_the_factor_graph_is_the_one_the_estimate_minimises():
    """``factor_graph()`` hands out every factor the engine optimised: started from poses 10 cm and 1° off,
    Levenberg-Marquardt on it returns to the finished estimate, and the estimate costs less than those poses."""
    truth = loop_path(steps=120)
    odom = drifting_odometry(truth, np.random.default_rng(1), bias=0.05, noise=0.02)
    slam = run(stream(truth, odom), initial_pose=truth[0])
    graph = slam.factor_graph()
    assert graph.size() == sum(slam.factor_counts[k] for k in ("prior", "odometry", "scan_match", "loop_closure"))
    rng = np.random.default_rng(0)
    estimate, shaken = gtsam.Values(), gtsam.Values()
    for k, p in enumerate(slam.keyframe_poses()):
        dx, dy, dt = rng.normal(0.0, (0.1, 0.1, math.radians(1.0)))
        estimate.insert(X(k), to_gtsam(p))
        shaken.insert(X(k), to_gtsam(Pose2(p.x + dx, p.y + dy, p.theta + dt)))
    assert graph.error(estimate) < graph.error(shaken)
    relaxed = gtsam.LevenbergMarquardtOptimizer(graph, shaken, gtsam.LevenbergMarquardtParams()).optimize()
    moved = gtsam.utilities.extractPose2(relaxed)[:, :2] - gtsam.utilities.extractPose2(estimate)[:, :2]
    assert np.max(np.hypot(*moved.T)) < 1e-3
