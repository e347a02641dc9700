import math

import numpy as np

from common.types import Pose2
from graphslam.coarse_match import (
    coarse_starts,
    heading_corrections,
    segment_directions,
    translation_correction,
)
from tests.synthetic import scan_at

TRUE = Pose2(-1.0, 0.5, 0.3)


def reference_at(pose: Pose2):
    pts = scan_at(pose, 0.0).points()
    return pose.transform_points(pts), np.mod(segment_directions(pts) + pose.theta, math.pi)


def test_heading_correction_of_a_turned_scan():
    _, ref_dirs = reference_at(TRUE)
    pts = scan_at(TRUE, 1.0).points()
    wrong = Pose2(TRUE.x, TRUE.y, TRUE.theta - 0.45)  # estimate drifted by 0.45 rad
    found = heading_corrections(np.mod(segment_directions(pts) + wrong.theta, math.pi), ref_dirs, max_correction=0.7)
    assert any(abs(f - 0.45) < math.radians(2) for f in found)


def test_translation_correction_of_a_shifted_scan():
    ref_pts, _ = reference_at(TRUE)
    shifted = ref_pts + np.array([-1.2, 0.7])
    dx, dy = translation_correction(shifted, ref_pts, window=2.0)
    assert abs(dx - 1.2) <= 0.15 and abs(dy + 0.7) <= 0.15  # within 1.5 cells of the 0.1 m raster


def test_translation_search_stays_in_its_window():
    ref_pts, _ = reference_at(TRUE)
    dx, dy = translation_correction(ref_pts + np.array([-1.5, 0.0]), ref_pts, window=0.5)
    assert abs(dx) <= 0.5 and abs(dy) <= 0.5


def test_coarse_starts_land_near_the_truth_from_far_off():
    ref_pts, ref_dirs = reference_at(TRUE)
    pts = scan_at(TRUE, 1.0).points()
    guess = TRUE.compose(Pose2(0.0, 0.0, -0.5))
    guess = Pose2(guess.x + 1.0, guess.y - 0.8, guess.theta)
    starts = coarse_starts(pts, guess, ref_pts, ref_dirs, max_heading=0.7, window=2.0)
    assert starts
    best = min(starts, key=lambda s: s.distance(TRUE) + abs(s.theta - TRUE.theta))
    assert best.distance(TRUE) < 0.3 and abs(best.theta - TRUE.theta) < math.radians(3)


def test_too_few_points_give_no_start():
    assert coarse_starts(np.zeros((3, 2)), TRUE, np.zeros((3, 2)), np.zeros(3), 0.5, 1.0) == []
