"""Correlative map-to-map matching: recovered transforms, the symmetric hexagon refused without a prior,
too little overlap and disagreeing maps refused with their reasons."""

import math

import pytest

from common.geometry import rectangle, regular_polygon
from common.types import Pose2, wrap_angle
from occupancy import FREE, OCCUPIED, MapImage
from occupancy.map_matching import MapMatchConfig, map_agreement, match_maps
from occupancy.transform import transform_map
from sim.arena import Arena

RES = 0.05
HEXAGON = regular_polygon((0.0, 0.0), 2.5, 6, 0.0)  # the thesis arena, r = 2.5 m
BOXES = [rectangle((0.8, 0.5), (0.6, 0.4)), rectangle((-1.05, -0.4), (0.3, 1.2))]
TRUE = Pose2(0.37, -0.22, 0.6)  # maps the moving map's frame into the reference's
CONFIG = MapMatchConfig()


@pytest.fixture(scope="module")
def hexagon() -> MapImage:
    return Arena([HEXAGON]).truth_map(RES)


@pytest.fixture(scope="module")
def boxes() -> MapImage:
    return Arena([HEXAGON], BOXES).truth_map(RES)


def _seen_from_another_frame(reference: MapImage, pose: Pose2) -> MapImage:
    """The reference as a robot whose frame ``pose`` maps into the reference's holds it."""
    return transform_map(reference, pose.inverse())


def _assert_near(found: Pose2, truth: Pose2, xy: float, theta: float) -> None:
    assert math.hypot(found.x - truth.x, found.y - truth.y) < xy
    assert abs(wrap_angle(found.theta - truth.theta)) < theta


def test_a_map_turned_and_shifted_is_found_without_a_prior(boxes):
    m = match_maps(boxes, _seen_from_another_frame(boxes, TRUE), None, CONFIG)
    assert m.accepted, m.reason
    _assert_near(m.pose, TRUE, 0.03, math.radians(0.5))
    assert m.agreement > 0.95 and m.overlap_cells > 5000
    assert m.ambiguity < 1.0 - CONFIG.max_ambiguity


def test_a_prior_near_the_truth_bounds_the_search(boxes):
    prior = Pose2(TRUE.x + 0.08, TRUE.y + 0.07, TRUE.theta + math.radians(3.0))
    m = match_maps(boxes, _seen_from_another_frame(boxes, TRUE), prior, CONFIG)
    assert m.accepted, m.reason
    _assert_near(m.pose, TRUE, 0.02, math.radians(0.3))


def test_a_prior_keeps_the_answer_inside_its_window(boxes):
    """The truth lies outside the window: the best pose found stays inside it."""
    prior = Pose2(TRUE.x + 0.6, TRUE.y, TRUE.theta)
    m = match_maps(boxes, _seen_from_another_frame(boxes, TRUE), prior, CONFIG)
    assert abs(wrap_angle(m.pose.theta - prior.theta)) <= CONFIG.window_theta + 1e-9
    assert not m.accepted or math.hypot(m.pose.x - TRUE.x, m.pose.y - TRUE.y) > 0.3


def test_the_symmetric_hexagon_is_ambiguous_without_a_prior(hexagon):
    m = match_maps(hexagon, _seen_from_another_frame(hexagon, TRUE), None, CONFIG)
    assert not m.accepted
    assert m.reason == "ambiguous"
    assert m.ambiguity > 1.0 - CONFIG.max_ambiguity
    assert m.agreement > 0.95  # the best fit is good, it just is not the only one


def test_the_symmetric_hexagon_is_accepted_with_a_prior_near_the_truth(hexagon):
    prior = Pose2(TRUE.x - 0.05, TRUE.y + 0.06, TRUE.theta - math.radians(2.0))
    m = match_maps(hexagon, _seen_from_another_frame(hexagon, TRUE), prior, CONFIG)
    assert m.accepted, m.reason
    _assert_near(m.pose, TRUE, 0.02, math.radians(0.3))


def test_too_little_overlap_is_refused_with_that_reason(boxes):
    patch = MapImage(boxes.pixels[40:50, 50:60].copy(), RES, boxes.origin_x + 50 * RES, boxes.origin_y + (boxes.height - 50) * RES)
    m = match_maps(boxes, patch, Pose2(0.0, 0.0, 0.0), CONFIG)
    assert not m.accepted
    assert m.reason == "too_little_overlap"
    assert m.overlap_cells < CONFIG.min_overlap_cells


def test_maps_that_contradict_each_other_are_refused_for_low_agreement(hexagon):
    inverted = hexagon.pixels.copy()
    inverted[hexagon.pixels == FREE] = OCCUPIED
    inverted[hexagon.pixels == OCCUPIED] = FREE
    m = match_maps(hexagon, MapImage(inverted, RES, hexagon.origin_x, hexagon.origin_y), Pose2(0.0, 0.0, 0.0), CONFIG)
    assert not m.accepted
    assert m.reason == "low_agreement"
    assert m.agreement < CONFIG.min_agreement - 0.2


def test_a_map_without_known_cells_is_refused():
    blank = MapImage.blank(0.0, 0.0, 1.0, 1.0, RES)
    m = match_maps(blank, blank, None, CONFIG)
    assert (m.pose, m.accepted, m.reason) == (None, False, "empty_map")


def test_agreement_at_a_pose_is_high_at_the_truth_and_low_a_quarter_metre_off(boxes):
    moving = _seen_from_another_frame(boxes, TRUE)
    overlap, agreement = map_agreement(boxes, moving, TRUE)
    assert overlap > 5000 and agreement > 0.97
    _, off = map_agreement(boxes, moving, Pose2(TRUE.x + 0.25, TRUE.y, TRUE.theta + math.radians(8.0)))
    assert off < agreement - 0.05
    assert map_agreement(boxes, MapImage.blank(0.0, 0.0, 1.0, 1.0, RES), TRUE) == (0, 0.0)


def test_a_coarser_grid_is_matched_too():
    coarse = Arena([HEXAGON], BOXES).truth_map(0.1)
    m = match_maps(coarse, _seen_from_another_frame(coarse, TRUE), None, CONFIG)
    assert m.accepted, m.reason
    _assert_near(m.pose, TRUE, 0.05, math.radians(1.0))
