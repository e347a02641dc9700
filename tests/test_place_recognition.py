"""Place descriptors: a place seen again, turned and shifted a little, is found with its relative heading."""

import math

import numpy as np

from common.types import Pose2
from graphslam.place_recognition import PlaceIndex, PlaceRecognitionConfig
from tests.synthetic import scan_at

PLACES = [Pose2(-3.5, -2.0, 0.3), Pose2(0.0, 0.0, 1.2), Pose2(3.5, 1.0, -2.0), Pose2(-1.0, 2.0, 3.0)]


def index_of(poses):
    index = PlaceIndex(PlaceRecognitionConfig())
    for p in poses:
        index.add(scan_at(p, 0.0).points())
    return index


def test_a_place_seen_again_turned_is_found_with_its_heading():
    for i, place in enumerate(PLACES):
        turn = 0.7 - 0.45 * i
        again = Pose2(place.x + 0.15, place.y - 0.1, place.theta + turn)
        index = index_of(PLACES + [again])
        found = index.query(len(PLACES), np.arange(len(PLACES)))
        assert found and found[0].keyframe == i
        assert abs(math.remainder(found[0].heading - turn, 2 * math.pi)) <= 2 * math.pi / 60  # one sector
        assert found[0].distance < 0.3


def test_only_eligible_places_and_good_enough_ones_are_returned():
    index = index_of(PLACES + [PLACES[1]])
    assert index.query(4, np.array([], int)) == []
    assert all(p.keyframe in (0, 2) for p in index.query(4, np.array([0, 2])))
    strict = PlaceIndex(PlaceRecognitionConfig(max_distance=0.01))
    for p in PLACES + [PLACES[1]]:
        strict.add(scan_at(p, 0.0).points())
    assert [p.keyframe for p in strict.query(4, np.array([0, 2, 3]))] == []
    assert [p.keyframe for p in strict.query(4, np.arange(4))] == [1]  # identical: distance 0


def test_the_index_grows_past_its_first_capacity():
    index = PlaceIndex(PlaceRecognitionConfig())
    for k in range(150):
        index.add(scan_at(PLACES[k % 4], 0.0).points())
    assert len(index) == 150
    assert index.query(149, np.arange(100))[0].keyframe % 4 == 149 % 4


def test_a_corridor_seen_from_its_other_end_takes_the_heading_the_estimate_allows():
    """A straight corridor looks the same turned by half a turn; the expected heading picks the right one."""
    x = np.arange(-15.0, 15.0, 0.05)
    walls = np.vstack([np.column_stack((x, np.full_like(x, y))) for y in (-1.0, 1.0)])
    turn = 0.3
    c, s = math.cos(turn), math.sin(turn)
    index = PlaceIndex(PlaceRecognitionConfig())
    index.add(walls)
    index.add(walls @ np.array([[c, -s], [s, c]]))  # the same place, seen turned by ``turn``
    sector = 2 * math.pi / 60
    for belief in (turn, turn + math.pi):
        (found,) = index.query(1, np.array([0]), expected=np.array([belief]), tolerance=0.4)
        assert abs(math.remainder(found.heading - belief, 2 * math.pi)) <= sector
    unrestricted = [p.heading for p in index.query(1, np.array([0]))]
    assert unrestricted and min(abs(math.remainder(h - turn, math.pi)) for h in unrestricted) <= sector
    assert index.query(1, np.array([0]), expected=np.array([turn + math.pi / 2]), tolerance=0.4) == []
