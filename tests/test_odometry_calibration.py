import math

import numpy as np
import pytest

from common.types import Pose2, Scan
from graphslam.odometry_calibration import HeadingDrift, HeadingNoise, OdometryCalibrationConfig
from graphslam.slam import GraphSlam, SlamConfig
from tests.synthetic import drifting_odometry, loop_path, stream


def pairs(drift: float, n: int, rng: np.random.Generator, noise: float = 0.005):
    """Odometry increments and the matched ones, whose rotation differs by ``drift · d`` plus noise."""
    for _ in range(n):
        d, theta = rng.uniform(0.2, 0.6), rng.uniform(-0.3, 0.3)
        heading = rng.uniform(-math.pi, math.pi)
        increment = Pose2(d * math.cos(heading), d * math.sin(heading), theta)
        yield increment, Pose2(increment.x, increment.y, theta + drift * d + rng.normal(0.0, noise))


def test_the_drift_per_metre_is_recovered_from_matched_increments():
    estimate = HeadingDrift(OdometryCalibrationConfig())
    for increment, matched in pairs(-0.004, 2000, np.random.default_rng(3)):
        estimate.observe(increment, matched, sigma=0.01)  # the noise model is looser than the noise
    assert estimate.sigma < 6e-4 and estimate.samples == 2000 and estimate.gated == 0
    assert abs(estimate.drift - -0.004) < 3 * estimate.sigma
    corrected = estimate.correct(Pose2(2.0, 0.0, 0.1))
    assert corrected.x == 2.0 and abs(corrected.theta - (0.1 - 0.008)) < 6 * estimate.sigma


def test_a_wrong_match_is_left_out_and_counted():
    rng = np.random.default_rng(4)
    estimate = HeadingDrift(OdometryCalibrationConfig())
    for increment, matched in pairs(0.003, 500, rng):
        estimate.observe(increment, matched, sigma=0.01)
    before = estimate.drift
    estimate.observe(Pose2(0.5, 0.0, 0.0), Pose2(0.5, 0.0, 0.4), sigma=0.01)  # a match 23° off
    estimate.observe(Pose2(0.5, 0.0, 0.0), Pose2(0.5, 0.0, 0.01), sigma=math.nan)  # no usable noise
    assert estimate.gated == 1 and estimate.samples == 500 and estimate.drift == before


def test_the_prior_holds_the_estimate_at_zero_until_the_evidence_outweighs_it():
    estimate = HeadingDrift(OdometryCalibrationConfig(prior_sigma=0.01))
    for increment, matched in pairs(0.01, 5, np.random.default_rng(5), noise=0.0):
        estimate.observe(increment, matched, sigma=0.05)
    assert 0.0 < estimate.drift < 0.001  # five short increments say little against the prior


def test_an_odometry_jump_and_back_costs_the_corrected_stream_nothing():
    """A glitch of 1 km and back would otherwise leave the drift of 2 km of "driving" in every later pose."""
    estimate = HeadingDrift(OdometryCalibrationConfig())
    for increment, matched in pairs(0.004, 500, np.random.default_rng(7), noise=0.0):
        estimate.observe(increment, matched, sigma=0.01)
    raw = [Pose2(0.0, 0.0, 0.0), Pose2(1.0, 0.0, 0.0), Pose2(1000.0, 0.0, 0.0), Pose2(1.0, 0.0, 0.0), Pose2(2.0, 0.0, 0.0)]
    corrected = [estimate.apply(p) for p in raw]
    assert estimate.jumps == 2
    turned = [c.theta - r.theta for c, r in zip(corrected, raw)]
    assert turned[1] == turned[3] and abs(turned[1] - estimate.drift) < 1e-12  # only the metres driven count
    assert abs(turned[4] - 2 * estimate.drift) < 1e-12


def test_disabled_it_changes_nothing():
    estimate = HeadingDrift(OdometryCalibrationConfig(enabled=False))
    for increment, matched in pairs(0.01, 50, np.random.default_rng(6)):
        estimate.observe(increment, matched, sigma=0.005)
    assert estimate.samples == 0 and estimate.drift == 0.0
    assert estimate.correct(Pose2(1.0, 0.5, 0.2)) == Pose2(1.0, 0.5, 0.2)


def test_wheels_that_drift_bring_the_pose_back_after_the_lidar_was_out():
    """Odometry turns 0.05 rad per metre more than the robot. A lap with the lidar on teaches the engine
    the drift; then the lidar is out for 6 m. Corrected, the wheels bring the pose back close enough for
    the first scans after the gap to register; uncorrected, they come back 17° off and the map breaks."""
    lap = loop_path(steps=120)
    truth = lap[:-1] + lap[:100]
    odom = drifting_odometry(truth, np.random.default_rng(2), bias=0.05, noise=0.01)
    blind = range(150, 192)
    items = [i for i in stream(truth, odom) if not (isinstance(i, Scan) and round((i.stamp - 100.0) / 0.2) in blind)]
    errors, summaries = {}, {}
    for enabled in (False, True):
        config = SlamConfig()
        config.loop_closure.enabled = False  # the wheels alone must carry the pose across the gap
        config.odometry_calibration.enabled = enabled
        config.odometry_calibration.prior_sigma = 0.1
        slam = GraphSlam(config, initial_pose=truth[0])
        for item in items:
            slam.add_scan(item) if isinstance(item, Scan) else slam.add_odometry(item)
        slam.finish()
        after = [(stamp, pose) for stamp, pose in slam.trajectory() if stamp > 100.0 + 0.2 * blind[-1]]
        errors[enabled] = max(pose.distance(truth[round((stamp - 100.0) / 0.2)]) for stamp, pose in after)
        summaries[enabled] = slam.summary()["odometry_calibration"]
    assert abs(summaries[True]["heading_drift_deg_per_m"] - math.degrees(-0.05)) < math.degrees(0.005)
    assert errors[True] < 0.08
    assert errors[False] > 0.5


def heading_pairs(error_sigma: float, n: int, rng: np.random.Generator, outliers: float = 0.0):
    """Drift-free odometry increments and matched ones whose heading differs by N(0, error_sigma²), a share
    ``outliers`` of them by a wrong match's 0.5 rad instead."""
    for k in range(n):
        increment = Pose2(0.5, 0.0, rng.uniform(-0.3, 0.3))
        error = 0.5 if k < outliers * n else rng.normal(0.0, error_sigma)
        yield increment, Pose2(increment.x, increment.y, increment.theta + error)


@pytest.mark.parametrize("true_scale", [0.36, 0.64, 2.25])
def test_the_heading_noise_scale_is_learnt_from_the_matches(true_scale):
    """The model says σ = 0.05 rad per increment; the wheels err by √scale of that."""
    noise = HeadingNoise(OdometryCalibrationConfig(heading_noise_bounds=(0.1, 4.0)))
    for increment, matched in heading_pairs(0.05 * math.sqrt(true_scale), 400, np.random.default_rng(8)):
        noise.observe(increment, matched, model_sigma=0.05)
    assert noise.samples == 400 and abs(noise.scale - true_scale) < 0.2 * true_scale
    np.testing.assert_allclose(noise.sigmas(np.array([0.1, 0.2, 0.05])), [0.1, 0.2, 0.05 * math.sqrt(noise.scale)])


def test_the_heading_noise_scale_keeps_to_its_bounds_and_waits_for_evidence():
    config = OdometryCalibrationConfig()  # bounds 0.25 and 4: σ within half and twice the model's
    noise = HeadingNoise(config)
    pairs_in = list(heading_pairs(0.005, 400, np.random.default_rng(9)))  # wheels ten times surer than the model
    for increment, matched in pairs_in[: config.heading_noise_min_pairs - 1]:
        noise.observe(increment, matched, model_sigma=0.05)
    assert noise.scale == 1.0  # too few pairs yet
    for increment, matched in pairs_in[config.heading_noise_min_pairs - 1:]:
        noise.observe(increment, matched, model_sigma=0.05)
    assert noise.scale == 0.25
    for increment, matched in heading_pairs(0.5, 400, np.random.default_rng(10)):  # wheels slipping ten times worse
        noise.observe(increment, matched, model_sigma=0.05)
    assert noise.scale == 4.0


def test_wrong_matches_make_the_wheels_look_worse_never_better():
    """A fifth of the matches wrong: the median moves up, so the wheels are trusted less, not more."""
    clean, spoilt = (HeadingNoise(OdometryCalibrationConfig(heading_noise_bounds=(0.01, 100.0))) for _ in range(2))
    for noise, outliers in ((clean, 0.0), (spoilt, 0.2)):
        for increment, matched in heading_pairs(0.03, 400, np.random.default_rng(11), outliers):
            noise.observe(increment, matched, model_sigma=0.05)
    assert abs(clean.scale - 0.36) < 0.07
    assert clean.scale < spoilt.scale < 3 * clean.scale


def test_disabled_or_without_a_usable_model_the_heading_noise_scale_stays_at_one():
    for config in (OdometryCalibrationConfig(heading_noise=False), OdometryCalibrationConfig(enabled=False)):
        noise = HeadingNoise(config)
        for increment, matched in heading_pairs(0.005, 100, np.random.default_rng(12)):
            noise.observe(increment, matched, model_sigma=0.05)
        assert noise.samples == 0 and noise.scale == 1.0
    noise = HeadingNoise(OdometryCalibrationConfig())
    noise.observe(Pose2(0.5, 0.0, 0.0), Pose2(0.5, 0.0, 0.01), model_sigma=0.0)
    noise.observe(Pose2(0.5, 0.0, 0.0), Pose2(0.5, 0.0, math.nan), model_sigma=0.05)
    assert noise.samples == 0
