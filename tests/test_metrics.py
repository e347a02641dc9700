"""Trajectory metrics: SE(2)-aligned ATE, Kümmerle relative motion error, association."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common.types import Odometry, Pose2
from graphslam.metrics import (
    MetricsError,
    absolute_trajectory_error,
    align_se2,
    associate,
    relative_motion_error,
)
from graphslam.readers import open_log
from graphslam.trajectory import Trajectory, read_tum

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def loop(n: int = 400) -> Trajectory:
    """A wobbly closed loop: positions on a 10 m × 6 m ellipse, heading along the path."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    x, y = 5.0 * np.cos(t) + 0.3 * np.sin(5 * t), 3.0 * np.sin(t)
    theta = np.arctan2(np.gradient(y), np.gradient(x))
    return Trajectory(100.0 + 0.1 * np.arange(n), np.column_stack((x, y, theta)))


def as_array(poses: list[Pose2]) -> np.ndarray:
    return np.array([[p.x, p.y, p.theta] for p in poses])


def moved(trajectory: Trajectory, motion: Pose2) -> Trajectory:
    xy = motion.transform_points(trajectory.poses[:, :2])
    theta = np.mod(trajectory.poses[:, 2] + motion.theta + math.pi, 2 * math.pi) - math.pi
    return Trajectory(trajectory.stamps.copy(), np.column_stack((xy, theta)))


def test_rigidly_moved_copy_has_zero_error():
    reference = loop()
    estimate = moved(reference, Pose2(12.0, -7.0, 2.5))
    ate = absolute_trajectory_error(reference, estimate)
    assert ate.rmse == pytest.approx(0.0, abs=1e-9)
    assert ate.pairs == len(reference.stamps)
    back = Pose2(12.0, -7.0, 2.5).inverse()
    assert (ate.alignment.x, ate.alignment.y, ate.alignment.theta) == pytest.approx((back.x, back.y, back.theta))
    rel = relative_motion_error(reference, estimate)
    assert rel.translation_mean == pytest.approx(0.0, abs=1e-9)
    assert rel.rotation_mean == pytest.approx(0.0, abs=1e-9)


def test_known_noise_gives_expected_rmse():
    rng = np.random.default_rng(7)
    reference = loop(5000)
    sigma = 0.1
    noisy = reference.poses.copy()
    noisy[:, :2] += rng.normal(0.0, sigma, size=(5000, 2))
    estimate = moved(Trajectory(reference.stamps, noisy), Pose2(-3.0, 4.0, -1.0))
    ate = absolute_trajectory_error(reference, estimate)
    assert ate.rmse == pytest.approx(sigma * math.sqrt(2.0), rel=0.03)  # 2-D isotropic noise
    assert ate.mean < ate.rmse < ate.max


def test_relative_error_of_a_stretched_and_turning_path():
    """Each 1 m step travelled as 1.1 m with an extra 0.01 rad turn: error 0.1 m and 0.01 rad per step."""
    steps = 50
    reference = [Pose2(0, 0, 0)]
    estimate = [Pose2(0, 0, 0)]
    for _ in range(steps):
        reference.append(reference[-1].compose(Pose2(1.0, 0.0, 0.05)))
        estimate.append(estimate[-1].compose(Pose2(1.1, 0.0, 0.06)))
    stamps = np.arange(steps + 1, dtype=float)
    rel = relative_motion_error(Trajectory(stamps, as_array(reference)), Trajectory(stamps, as_array(estimate)))
    assert rel.pairs == steps
    assert rel.translation_mean == pytest.approx(0.1)
    assert rel.rotation_mean == pytest.approx(0.01)
    assert rel.translation_std == pytest.approx(0.0, abs=1e-9)


def test_align_se2_matches_svd_umeyama():
    rng = np.random.default_rng(3)
    ref = rng.normal(size=(30, 2)) * 5
    est = Pose2(1.0, 2.0, 0.7).transform_points(ref) + rng.normal(scale=0.3, size=(30, 2))
    # Umeyama without scale, by SVD of the cross-covariance
    mu_r, mu_e = ref.mean(0), est.mean(0)
    u, _, vt = np.linalg.svd((ref - mu_r).T @ (est - mu_e))
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    rotation = u @ d @ vt
    translation = mu_r - rotation @ mu_e
    fit = align_se2(ref, est)
    assert fit.matrix()[:2, :2] == pytest.approx(rotation)
    assert [fit.x, fit.y] == pytest.approx(translation)


def test_association_is_nearest_one_to_one_within_tolerance():
    ref = np.array([1.0, 2.0, 3.0, 4.0])
    est = np.array([3.005, 0.999, 1.004, 2.5, 4.1])
    ref_idx, est_idx = associate(ref, est, max_dt=0.02)
    assert list(ref_idx) == [0, 2]
    assert list(est_idx) == [1, 0]
    # two reference stamps nearest to one estimate: the closer one keeps it
    ref_idx, est_idx = associate(np.array([1.0, 1.01]), np.array([1.008]), max_dt=0.02)
    assert (list(ref_idx), list(est_idx)) == ([1], [0])


def test_too_few_matches_raise():
    reference = loop(10)
    late = Trajectory(reference.stamps + 5.0, reference.poses)
    with pytest.raises(MetricsError, match="within 0.02 s"):
        absolute_trajectory_error(reference, late)
    shifted = Trajectory(reference.stamps + 0.01, reference.poses)
    assert absolute_trajectory_error(reference, shifted).pairs == 10


def test_intel_semisynth_odometry_error():
    clf, gt = DATA / "intel-semisynth.clf", DATA / "intel-semisynth.gt.tum"
    if not (clf.exists() and gt.exists()):
        pytest.skip("shared data intel-semisynth.clf / .gt.tum not present (../shared/data)")
    odometry = [item for item in open_log(clf) if isinstance(item, Odometry)]
    estimate = Trajectory(np.array([o.stamp for o in odometry]), as_array([o.pose for o in odometry]))
    reference = read_tum(gt)
    ate = absolute_trajectory_error(reference, estimate)
    assert ate.pairs == 910
    assert 4.1 < ate.rmse < 5.1  # the data README: odometry alone is about 4.6 m
    rel = relative_motion_error(reference, estimate)
    assert 0.0 < rel.translation_mean < 0.1
