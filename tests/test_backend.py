"""A drifted square loop: one true loop closure fixes it, one false one does not break it."""

import math

import gtsam
import numpy as np
import pytest

from common.types import Pose2
from graphslam.backend import BackendConfig, Constraint, PoseGraph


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


def test_a_corridor_match_without_odometry_stays_solvable():
    """No information along the corridor's axis would leave the new pose undetermined: the floor keeps it solvable."""
    graph = PoseGraph(BackendConfig())
    graph.add_pose(0, Pose2(0.0, 0.0, 0.0), prior=True)
    graph.add_pose(1, Pose2(1.0, 0.0, 0.0))
    assert graph.add_scan_match(0, 1, Pose2(1.0, 0.0, 0.0), np.diag([0.0, 1e4, 1e4]))
    graph.update()
    assert graph.poses()[1].distance(Pose2(1.0, 0.0, 0.0)) < 1e-6
    assert graph.recoveries == 0


def test_a_factor_that_is_not_finite_is_refused_and_counted():
    graph = PoseGraph(BackendConfig())
    graph.add_pose(0, Pose2(0.0, 0.0, 0.0), prior=True)
    graph.add_pose(1, Pose2(1.0, 0.0, 0.0))
    assert not graph.add_scan_match(0, 1, Pose2(1.0, 0.0, 0.0), np.full((3, 3), np.nan))
    assert graph.factor_counts["refused_scan_match"] == 1 and graph.factor_counts["scan_match"] == 0


def test_an_indeterminate_system_is_recovered_without_the_new_closures():
    """iSAM2 refuses a batch whose new pose nothing constrains: it is rebuilt, the pose held at its guess, and counted."""
    graph = PoseGraph(BackendConfig())
    graph.add_pose(0, Pose2(0.0, 0.0, 0.0), prior=True)
    graph.add_pose(1, Pose2(1.0, 0.0, 0.0))
    graph.add_odometry(0, 1, Pose2(1.0, 0.0, 0.0))
    graph.update()
    graph.add_pose(2, Pose2(2.0, 0.0, 0.0))  # only a closure reaches it, and that one says nothing about theta
    graph._add_between(  # a factor whose noise model carries no information at all: as singular as it gets
        Constraint("loop_closure", 1, 2, Pose2(1.0, 0.0, 0.0), np.zeros((3, 3))),
        gtsam.noiseModel.Gaussian.Information(np.diag([1e4, 1e4, 0.0])),
    )
    graph.update()
    assert graph.recoveries == 1
    assert graph.factor_counts["dropped_loop_closure"] == 1 and graph.factor_counts["loop_closure"] == 0
    assert graph.poses()[2].distance(Pose2(2.0, 0.0, 0.0)) < 1e-6
    graph.add_pose(3, Pose2(3.0, 0.0, 0.0))
    graph.add_odometry(2, 3, Pose2(1.0, 0.0, 0.0))
    graph.update()  # the rebuilt solver goes on
    assert len(graph.poses()) == 4


def test_the_chain_fuses_each_links_odometry_and_scan_match_but_holds_no_closure(truth):
    graph, drifted = build(truth, 0.02)
    chain = graph.chain()
    np.testing.assert_allclose(chain.poses, [(p.x, p.y, p.theta) for p in drifted], atol=1e-9)  # odometry alone
    odometry = graph.odometry_noise(drifted[4].between(drifted[5])).covariance()
    np.testing.assert_allclose(chain.covariance[5], odometry)

    match = np.diag([1e6, 1e6, 1e6])  # a scan match far surer than the odometry, with the true motion
    graph.add_scan_match(4, 5, truth[4].between(truth[5]), match)
    graph.add_loop_closure(0, 5, drifted[0].between(drifted[5]), np.eye(3) * 1e6)
    chain = graph.chain()
    assert chain.poses.shape == (len(drifted), 3) and chain.covariance.shape == (len(drifted), 3, 3)
    np.testing.assert_allclose(chain.covariance[4], graph.odometry_noise(drifted[3].between(drifted[4])).covariance())
    np.testing.assert_allclose(chain.covariance[5], np.linalg.inv(np.linalg.inv(odometry) + match))
    link = Pose2(*chain.poses[4]).between(Pose2(*chain.poses[5]))
    assert link.distance(truth[4].between(truth[5])) < 1e-4
    assert abs(link.theta - truth[4].between(truth[5]).theta) < 1e-4
    later = Pose2(*chain.poses[5]).between(Pose2(*chain.poses[9]))  # the links after it are odometry's again
    assert later.distance(drifted[5].between(drifted[9])) < 1e-9
