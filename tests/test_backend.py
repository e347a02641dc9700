"""A drifted square loop: one true loop closure fixes it, one false one does not break it."""

import math

import numpy as np
import pytest

from common.types import Pose2
from graphslam.backend import BackendConfig, PoseGraph


def square(n_side: int = 10, side: float = 4.0) -> list[Pose2]:
    poses = [Pose2(0.0, 0.0, 0.0)]
    step = side / n_side
    for i in range(4 * n_side):
        turn = math.pi / 2 if (i + 1) % n_side == 0 else 0.0
        poses.append(poses[-1].compose(Pose2(step, 0.0, turn)))
    return poses


def build(truth: list[Pose2], bias: float) -> tuple[PoseGraph, list[Pose2]]:
    graph = PoseGraph(BackendConfig())
    drifted = [truth[0]]
    for a, b in zip(truth[:-1], truth[1:]):
        m = a.between(b)
        m = Pose2(m.x, m.y, m.theta + bias)
        drifted.append(drifted[-1].compose(m))
    for k, p in enumerate(drifted):
        graph.add_pose(k, p, prior=(k == 0))
    for k in range(1, len(drifted)):
        graph.add_odometry(k - 1, k, drifted[k - 1].between(drifted[k]))
    graph.update()
    return graph, drifted


def end_error(graph: PoseGraph, truth: list[Pose2]) -> float:
    return graph.poses()[-1].distance(truth[-1])


LOOP_INFO = np.diag([1e4, 1e4, 1e4])


@pytest.fixture
def truth():
    return square()


def test_true_loop_closure_removes_the_drift(truth):
    graph, drifted = build(truth, bias=0.01)
    before = end_error(graph, truth)
    assert before > 0.3
    graph.add_loop_closure(0, len(truth) - 1, truth[0].between(truth[-1]), LOOP_INFO)
    graph.update(iterations=3)
    after = end_error(graph, truth)
    assert after < 0.05
    assert graph.factor_counts["loop_closure"] == 1


def test_false_loop_closure_does_not_pull_the_graph_off(truth):
    graph, _ = build(truth, bias=0.01)
    n = len(truth) - 1
    graph.add_loop_closure(0, n, truth[0].between(truth[-1]), LOOP_INFO)
    graph.update(iterations=3)
    good = graph.poses()
    # a wrong closure: pose 15 (middle of the second side) "matches" the start
    graph.add_loop_closure(0, 15, Pose2(0.0, 0.0, 0.0), LOOP_INFO)
    graph.update(iterations=5)
    graph.optimise_batch()
    shifted = max(a.distance(b) for a, b in zip(good, graph.poses()))
    assert shifted < 0.15
    assert graph.poses()[15].distance(truth[15]) < 0.2


def test_gaussian_closure_would_be_pulled_off(truth):
    """The same false closure without the robust kernel distorts the graph (why the kernel is there)."""
    graph, _ = build(truth, bias=0.01)
    n = len(truth) - 1
    graph.add_scan_match(0, n, truth[0].between(truth[-1]), LOOP_INFO)
    graph.add_scan_match(0, 15, Pose2(0.0, 0.0, 0.0), LOOP_INFO)
    graph.optimise_batch()
    assert graph.poses()[15].distance(truth[15]) > 1.0
