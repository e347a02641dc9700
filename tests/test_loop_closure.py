"""Loop-closure verification: plain closures, searched ones held back until an independent match agrees,
windows from the marginal covariance narrowed by the chain's, and the ambiguity test in a corridor."""

import math

import gtsam
import numpy as np
import pytest

from common.types import Pose2
from graphslam.backend import BackendConfig, Chain, PoseGraph
from graphslam.loop_closure import LoopCloser, LoopClosureConfig, chain_window, uncertainty, window
from graphslam.registration import voxel_downsample
from tests.synthetic import cast, loop_path, scan_at

TIGHT = np.diag([0.02**2, 0.02**2, 0.01**2])  # a pose the graph is sure of: small windows
LOOSE = np.diag([0.5**2, 0.5**2, 0.3**2])  # after a long unclosed stretch
SEARCH = LoopClosureConfig(check_every=1, search_every=1)


def setup():
    """Keyframes along two rounds of the loop path; poses of the second round are given by the test."""
    truth = loop_path(steps=100)[:-1]
    path = truth + truth  # the second round revisits every place
    points = [voxel_downsample(scan_at(p, 0.0).points(), 0.05) for p in path]
    travel = np.concatenate(([0.0], np.cumsum([a.distance(b) for a, b in zip(path[:-1], path[1:])])))
    return path, points, travel


def as_rows(poses):
    return np.array([(p.x, p.y, p.theta) for p in poses])


def drifted(path, drift: Pose2, start: int = 100):
    return list(path[:start]) + [p.compose(drift) for p in path[start:]]


def test_the_window_follows_the_marginal_covariance():
    config = LoopClosureConfig()
    assert window(uncertainty(TIGHT, config), config) == (0.5, 0.1)  # clipped to the least windows
    t, r = window(uncertainty(LOOSE, config), config)
    assert t == 1.5 and r == 0.7  # 3 sigma of 0.5 m; 3 x 0.3 rad clipped to 0.7
    assert window(uncertainty(np.diag([4.0**2, 0.1**2, 0.01]), config), config)[0] == 6.0  # clipped


def test_the_chain_bound_covers_sampled_chains_with_independent_or_shared_link_errors():
    """First-order propagation of the links' covariances along a turning chain against 2000 sampled chains
    (each link perturbed on the right, as GTSAM's between factor does): the bound covers chains whose links
    err independently, and is reached when every link makes the same error."""
    link = Pose2(0.5, 0.0, 0.08)
    sigmas = np.array([0.02, 0.01, 0.005])
    nominal = [Pose2(0.0, 0.0, 0.3)]
    for _ in range(20):
        nominal.append(nominal[-1].compose(link))
    chain = Chain(as_rows(nominal), np.repeat(np.diag(sigmas**2)[None], len(nominal), axis=0))
    t, r = chain_window(chain, as_rows(nominal), 0, 20, LoopClosureConfig(window_sigmas=1.0))

    def spread(shared: bool) -> tuple[float, float]:
        rng = np.random.default_rng(0)
        ends = []
        for _ in range(2000):
            pose = gtsam.Pose2(nominal[0].x, nominal[0].y, nominal[0].theta)
            noise = rng.normal(0.0, sigmas, (20, 3))
            for e in noise[:1].repeat(20, axis=0) if shared else noise:
                pose = pose.compose(gtsam.Pose2(link.x, link.y, link.theta)).compose(gtsam.Pose2.Expmap(e))
            ends.append((pose.x(), pose.y(), pose.theta()))
        ends = np.array(ends)
        return math.sqrt(np.linalg.eigvalsh(np.cov(ends[:, :2].T))[-1]), float(np.std(ends[:, 2]))

    independent, shared = spread(False), spread(True)
    assert t > 2 * independent[0] and r > 2 * independent[1]
    assert 0.75 * t < shared[0] < 1.05 * t  # the turning chain spreads the shared errors over directions
    assert shared[1] == pytest.approx(r, rel=0.05)


@pytest.mark.parametrize(
    "link_sigmas, chain_is_truth, searched",
    [
        ((0.001, 0.001, 1e-4), False, False),  # the chain is sure and agrees with the estimate: no room for a metre
        ((0.05, 0.05, 0.02), False, True),  # loose links: the marginal's window stands
        ((0.001, 0.001, 1e-4), True, True),  # other factors moved the estimate off the chain: the window covers it
    ],
)
def test_the_window_covers_what_the_chain_between_the_two_allows(link_sigmas, chain_is_truth, searched):
    """The marginal is loose, but the odometry and scan matches since the candidate may be tight: then the
    pose cannot be a metre off relative to it, the window shrinks and no far-off closure is claimed, unless
    the chain itself puts the pose there."""
    path, points, travel = setup()
    estimate = drifted(path, Pose2(0.8, -0.5, 0.6))
    links = np.repeat(np.diag(np.square(link_sigmas))[None], len(path), axis=0)
    chain = Chain(as_rows(path if chain_is_truth else estimate), links)
    closer = LoopCloser(SEARCH)
    assert closer.close(130, points[130], travel, points, as_rows(estimate), LOOSE, chain=chain) == []
    assert (closer._pending is not None) == searched
    if searched:
        assert closer._pending.alignment.pose.distance(path[130]) < 0.05


def test_plain_closure_on_a_slightly_drifted_revisit():
    path, points, travel = setup()
    closer = LoopCloser(LoopClosureConfig())
    estimate = list(path)
    k = 130
    estimate[k] = path[k].compose(Pose2(0.15, -0.1, 0.04))
    closures = closer.close(k, points[k], travel, points, as_rows(estimate), TIGHT)
    assert closures and not closures[0].searched
    c = closures[0]
    assert c.candidate < 100 and c.alignment.pose.distance(path[k]) < 0.03


def test_far_off_closure_is_held_back_until_an_independent_match_agrees():
    path, points, travel = setup()
    closer = LoopCloser(SEARCH)
    estimate = drifted(path, Pose2(0.8, -0.5, 0.6))  # beyond ICP's basin: only the correlative search finds it
    assert closer.close(130, points[130], travel, points, as_rows(estimate), LOOSE) == []
    assert closer._pending is not None and closer._pending.keyframe == 130
    second = closer.close(131, points[131], travel, points, as_rows(estimate), LOOSE)
    assert [c.keyframe for c in second] == [130, 131] and all(c.searched for c in second)
    for c in second:
        assert c.alignment.pose.distance(path[c.keyframe]) < 0.05
        assert abs(math.remainder(c.alignment.pose.theta - path[c.keyframe].theta, 2 * math.pi)) < 0.02


def test_a_tight_covariance_does_not_search_for_an_implausible_correction():
    path, points, travel = setup()
    closer = LoopCloser(SEARCH)
    estimate = drifted(path, Pose2(0.8, -0.5, 0.6))
    assert closer.close(130, points[130], travel, points, as_rows(estimate), TIGHT) == []
    assert closer._pending is None


def test_a_wrong_claim_is_never_added_and_the_right_pair_keeps_full_weight():
    """A searched closure that no later match confirms never reaches the graph (it expires); two that agree
    are added, and after optimisation their robust kernel leaves them at (almost) full weight."""
    path, points, travel = setup()
    closer = LoopCloser(SEARCH.model_copy(update={"confirm_within": 2}))
    estimate = drifted(path, Pose2(0.8, -0.5, 0.6))
    assert closer.close(130, points[130], travel, points, as_rows(estimate), LOOSE) == []
    far = list(estimate)
    for k in (131, 132, 133):  # the next keyframes see no candidate: the claim expires unconfirmed
        far[k] = Pose2(50.0, 50.0, 0.0)
        assert closer.close(k, points[k], travel, points, as_rows(far), LOOSE) == []
    assert closer._pending is None and closer.unconfirmed == 1

    assert closer.close(140, points[140], travel, points, as_rows(estimate), LOOSE) == []
    pair = closer.close(141, points[141], travel, points, as_rows(estimate), LOOSE)
    assert len(pair) == 2
    graph = PoseGraph(BackendConfig())
    for k, pose in enumerate(estimate[:142]):
        graph.add_pose(k, pose, prior=k == 0)
        if k:
            graph.add_odometry(k - 1, k, path[k - 1].between(path[k]))
    for c in pair:
        graph.add_loop_closure(c.candidate, c.keyframe, path[c.candidate].between(c.alignment.pose), c.alignment.information)
    graph.optimise_batch()
    poses = graph.poses()
    width = BackendConfig().robust_kernel_width
    for c in graph.constraints:
        if c.kind != "loop_closure":
            continue
        e = np.array(poses[c.i].between(poses[c.j]).between(c.motion).matrix()[:2, 2].tolist() + [0.0])
        e[2] = math.remainder(c.motion.theta - poses[c.i].between(poses[c.j]).theta, 2 * math.pi)
        weight = 1.0 / (1.0 + float(e @ c.information @ e) / width**2)  # the Cauchy kernel's weight
        assert weight > 0.9


def test_a_corridor_revisit_far_off_along_the_axis_is_refused_as_ambiguous():
    walls = np.array([(-40.0, -1.0, 40.0, -1.0), (-40.0, 1.0, 40.0, 1.0)])
    angles = -math.pi + 2 * math.pi / 360 * np.arange(360)

    def corridor_points(pose: Pose2) -> np.ndarray:
        r = cast(pose, angles, walls, max_range=8.0)
        ok = np.isfinite(r)
        return voxel_downsample(np.column_stack((r[ok] * np.cos(angles[ok]), r[ok] * np.sin(angles[ok]))), 0.05)

    first = [Pose2(-20.0 + 0.5 * i, 0.0, 0.0) for i in range(60)]  # along the corridor, then back
    back = [Pose2(10.0 - 0.5 * i, 0.0, math.pi) for i in range(40)]
    path = first + back
    points = [corridor_points(p) for p in path]
    travel = np.concatenate(([0.0], np.cumsum([a.distance(b) for a, b in zip(path[:-1], path[1:])])))
    estimate = list(path[:60]) + [p.compose(Pose2(1.5, 0.0, 0.0)) for p in path[60:]]  # 1.5 m off along the axis
    closer = LoopCloser(SEARCH.model_copy(update={"small_correction": (0.0, 0.0)}))  # the search alone
    for k in range(80, 84):
        assert closer.close(k, points[k], travel, points, as_rows(estimate), LOOSE) == []
    assert closer.ambiguous >= 1 and closer._pending is None
    # ICP from the estimate stays where it starts: such a plain closure may stand, but says nothing along the axis
    plain = LoopCloser(LoopClosureConfig()).close(80, points[80], travel, points, as_rows(estimate), LOOSE)
    for c in plain:
        along, across = np.linalg.eigvalsh(c.alignment.information[:2, :2])
        assert along < 1e-6 * across


def test_a_revisit_far_beyond_the_window_is_recognised_and_confirmed():
    """Metres of drift, more than any search window: the place is recognised by its look, held back, and the
    next keyframe's independent recognition confirms it."""
    path, points, travel = setup()
    drift = Pose2(12.0, -8.0, 0.9)  # the whole second round shifted and turned in the world
    estimate = list(path[:100]) + [drift.compose(p) for p in path[100:]]
    lost = np.diag([10.0**2, 10.0**2, 0.5**2])  # 3 sigma = 30 m: the local window (6 m) cannot cover it
    marginal = lambda i: lost if i >= 100 else TIGHT  # noqa: E731  the first round is certain, the second lost
    closer = LoopCloser(SEARCH)
    assert closer.close(130, points[130], travel, points, as_rows(estimate), lost, marginal) == []
    assert closer._pending is not None and closer.recognised >= 1
    pair = closer.close(131, points[131], travel, points, as_rows(estimate), lost, marginal)
    assert [c.keyframe for c in pair] == [130, 131]
    for c in pair:
        assert c.candidate % 100 in range(c.keyframe % 100 - 12, c.keyframe % 100 + 13)  # the same place
        assert c.alignment.pose.distance(path[c.keyframe]) < 0.05
        assert abs(math.remainder(c.alignment.pose.theta - path[c.keyframe].theta, 2 * math.pi)) < 0.02


def test_recognition_is_off_while_the_window_covers_the_uncertainty():
    path, points, travel = setup()
    estimate = list(path[:100]) + [Pose2(12.0, -8.0, 0.9).compose(p) for p in path[100:]]
    closer = LoopCloser(SEARCH)
    for k in (130, 131):
        assert closer.close(k, points[k], travel, points, as_rows(estimate), LOOSE) == []
    assert closer.recognised == 0 and closer._pending is None


def test_a_recognised_place_farther_than_the_uncertainty_relative_to_it_is_implausible():
    """The candidates are as uncertain as the query (what they share cancels in the relative pose), so a
    correction of 14 m cannot be explained: the places are not even verified."""
    path, points, travel = setup()
    estimate = list(path[:100]) + [Pose2(12.0, -8.0, 0.9).compose(p) for p in path[100:]]
    lost = np.diag([10.0**2, 10.0**2, 0.5**2])
    closer = LoopCloser(SEARCH)
    for k in (130, 131):
        assert closer.close(k, points[k], travel, points, as_rows(estimate), lost, lambda i: lost) == []
    assert closer.implausible >= 2 and closer.recognised == 0 and closer._pending is None
