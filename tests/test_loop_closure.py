"""Loop-closure verification: plain closures, and far-off ones held back until confirmed."""

import math

import numpy as np

from common.types import Pose2
from graphslam.loop_closure import LoopCloser, LoopClosureConfig
from graphslam.registration import voxel_downsample
from tests.synthetic import loop_path, scan_at


def setup(n_first: int = 100):
    """Keyframes along two rounds of the loop path; poses of the second round are given by the test."""
    truth = loop_path(steps=100)[:-1]
    path = truth + truth  # second round revisits every place
    points = [voxel_downsample(scan_at(p, 0.0).points(), 0.05) for p in path]
    travel = np.concatenate(([0.0], np.cumsum([a.distance(b) for a, b in zip(path[:-1], path[1:])])))
    return path, points, travel


def as_rows(poses):
    return np.array([(p.x, p.y, p.theta) for p in poses])


def test_plain_closure_on_a_slightly_drifted_revisit():
    path, points, travel = setup()
    closer = LoopCloser(LoopClosureConfig(), submap_radius=60.0)
    estimate = list(path)
    k = 130
    estimate[k] = path[k].compose(Pose2(0.15, -0.1, 0.04))
    closures = closer.close(k, points[k], travel, points, as_rows(estimate))
    assert closures and not closures[0].confirmed
    c = closures[0]
    assert c.candidate < 100 and c.alignment.pose.distance(path[k]) < 0.03


def test_far_off_closure_is_held_back_then_confirmed():
    path, points, travel = setup()
    # a short loop with a large drift: widen the drift bound accordingly
    closer = LoopCloser(LoopClosureConfig(check_every=1, drift_per_metre=(0.1, 0.05)), submap_radius=60.0)
    drift = Pose2(0.8, -0.5, 0.6)  # beyond ICP's basin: found only by the coarse search
    estimate = list(path[:100]) + [p.compose(drift) for p in path[100:]]
    first = closer.close(130, points[130], travel, points, as_rows(estimate))
    assert first == [] and closer._pending is not None
    second = closer.close(131, points[131], travel, points, as_rows(estimate))
    assert len(second) == 2 and all(c.confirmed for c in second)
    assert {c.keyframe for c in second} == {130, 131}
    for c in second:
        assert c.alignment.pose.distance(path[c.keyframe]) < 0.05
        assert abs(math.remainder(c.alignment.pose.theta - path[c.keyframe].theta, 2 * math.pi)) < 0.02


def test_drift_bound_refuses_implausible_corrections():
    """The same revisit after a short path: a 0.6 rad heading error is not searched for."""
    path, points, travel = setup()
    closer = LoopCloser(LoopClosureConfig(check_every=1), submap_radius=60.0)
    estimate = list(path[:100]) + [p.compose(Pose2(0.8, -0.5, 0.6)) for p in path[100:]]
    assert closer.close(130, points[130], travel, points, as_rows(estimate)) == []
    assert closer._pending is None


def test_unconfirmed_far_off_closure_expires():
    path, points, travel = setup()
    cfg = LoopClosureConfig(check_every=1, confirm_within=2, drift_per_metre=(0.1, 0.05))
    closer = LoopCloser(cfg, submap_radius=60.0)
    estimate = list(path[:100]) + [p.compose(Pose2(0.8, -0.5, 0.6)) for p in path[100:]]
    assert closer.close(130, points[130], travel, points, as_rows(estimate)) == []
    rejected = closer.rejected
    # the next keyframes see a different place (no candidates): the pending closure expires
    far = list(estimate)
    for k in (131, 132, 133):
        far[k] = Pose2(50.0, 50.0, 0.0)
        closer.close(k, points[k], travel, points, as_rows(far))
    assert closer._pending is None and closer.rejected == rejected + 1
