import math

import numpy as np
import pytest

from common.geometry import (
    GeometryError,
    points_in_polygon,
    rectangle,
    regular_polygon,
    union_boundary,
)
from common.raycast import Fan, cast_fans
from occupancy import FREE, OCCUPIED, UNKNOWN
from sim.arena import Arena, ArenaError
from sim.scenario import load_scenario

SQUARE = rectangle((0.0, 0.0), (4.0, 4.0))  # walls at x, y = ±2
CROSS = Fan(0.0, math.pi / 2, 4)  # +x, +y, -x, -y


def test_ranges_in_a_square_room_match_hand_computation():
    arena = Arena([SQUARE])
    ranges = arena.cast(np.array([[1.0, 0.5]]), np.array([0.0]), CROSS, 10.0)
    np.testing.assert_allclose(ranges[0], [1.0, 1.5, 3.0, 2.5])
    # the fan turns with the heading: beam 0 now points along +y
    turned = arena.cast(np.array([[1.0, 0.5]]), np.array([math.pi / 2]), CROSS, 10.0)
    np.testing.assert_allclose(turned[0], [1.5, 3.0, 2.5, 1.0])
    diagonal = arena.cast(np.zeros((1, 2)), np.array([math.pi / 4]), Fan(0.0, 1.0, 1), 10.0)
    assert diagonal[0, 0] == pytest.approx(2.0 * math.sqrt(2.0))


def test_beyond_max_range_is_inf():
    ranges = Arena([SQUARE]).cast(np.array([[1.0, 0.5]]), np.array([0.0]), CROSS, 2.0)
    assert ranges[0, 0] == pytest.approx(1.0) and ranges[0, 1] == pytest.approx(1.5)
    assert np.isinf(ranges[0, 2]) and np.isinf(ranges[0, 3])


def test_discs_and_segments_of_bodies_stop_rays_except_for_their_owner():
    arena = Arena([SQUARE])
    occ = arena.occluders.with_bodies(discs=np.array([[1.5, 0.0, 0.25]]), disc_owner=np.array([7]))
    seen = cast_fans(np.zeros((1, 2)), np.zeros(1), CROSS, occ, 10.0, source_ids=np.array([0]))
    assert seen[0, 0] == pytest.approx(1.25)
    own = cast_fans(np.zeros((1, 2)), np.zeros(1), CROSS, occ, 10.0, source_ids=np.array([7]))
    assert own[0, 0] == pytest.approx(2.0)
    box = np.hstack((rectangle((0.0, 1.0), (0.4, 0.2)), np.roll(rectangle((0.0, 1.0), (0.4, 0.2)), -1, axis=0)))
    occ = arena.occluders.with_bodies(segments=box, segment_owner=np.full(4, 3))
    seen = cast_fans(np.zeros((1, 2)), np.zeros(1), CROSS, occ, 10.0, source_ids=np.array([0]))
    assert seen[0, 1] == pytest.approx(0.9)


def _dense_reference(origins, headings, fan, occ, max_range):
    """Every beam against every segment and disc, the slow obvious way."""
    out = np.full((len(origins), fan.count), np.inf)
    for r, (o, h) in enumerate(zip(origins, headings)):
        for k, a in enumerate(fan.angles):
            d = np.array([math.cos(h + a), math.sin(h + a)])
            for s in occ.segments:
                e, w = s[2:] - s[:2], s[:2] - o
                den = d[0] * e[1] - d[1] * e[0]
                if abs(den) < 1e-12:
                    continue
                t, u = (w[0] * e[1] - w[1] * e[0]) / den, (w[0] * d[1] - w[1] * d[0]) / den
                if t > 0 and 0 <= u <= 1:
                    out[r, k] = min(out[r, k], t)
            for c in occ.discs:
                w = c[:2] - o
                b = w @ d
                disc = b * b - (w @ w - c[2] ** 2)
                if disc >= 0 and b - math.sqrt(disc) > 0:
                    out[r, k] = min(out[r, k], b - math.sqrt(disc))
    out[out > max_range] = np.inf
    return out


@pytest.mark.parametrize("fan", [Fan(-math.pi, 2 * math.pi / 101, 101), Fan(2.5, 0.013, 150), Fan(0.0, math.pi / 4, 8)])
@pytest.mark.parametrize("max_range", [10.0, 0.8])
def test_culled_casting_equals_dense_casting(fan, max_range):
    arena = load_scenario("thesis-3").build_arena()
    rng = np.random.default_rng(3)
    discs = np.column_stack((rng.uniform(-1.5, 1.5, (4, 2)), rng.uniform(0.05, 0.2, 4)))
    occ = arena.occluders.with_bodies(discs=discs, disc_owner=np.full(4, -1))
    origins = np.array([[-0.5, -1.8], [-0.5, 0.9], [1.8, 0.0], [0.6, -0.7]])
    headings = rng.uniform(-math.pi, math.pi, len(origins))
    fast = cast_fans(origins, headings, fan, occ, max_range)
    slow = _dense_reference(origins, headings, fan, occ, max_range)
    np.testing.assert_array_equal(np.isinf(fast), np.isinf(slow))
    np.testing.assert_allclose(fast[np.isfinite(fast)], slow[np.isfinite(slow)], atol=1e-9)


def test_two_rooms_are_joined_through_the_passage():
    arena = load_scenario("thesis-4").build_arena()
    apothem = 2.5 * math.sqrt(3) / 2
    down = arena.cast(np.array([[0.0, 5.0]]), np.array([-math.pi / 2]), Fan(0.0, 1.0, 1), 20.0)
    assert down[0, 0] == pytest.approx(10.0 + apothem)  # to the far wall of the other room
    beside = arena.cast(np.array([[1.0, 5.0 - apothem + 0.05]]), np.array([-math.pi / 2]), Fan(0.0, 1.0, 1), 20.0)
    assert beside[0, 0] == pytest.approx(0.05)  # the room's wall is still there beside the passage
    assert arena.contains(np.array([[0.0, 0.0], [0.0, 5.0], [0.0, -5.0]])).all()
    assert not arena.contains(np.array([[1.0, 0.0], [3.0, 5.0]])).any()


def test_union_boundary_drops_the_inner_edges():
    a = rectangle((0.0, 0.0), (2.0, 2.0))
    b = rectangle((1.5, 0.0), (2.0, 1.0))  # sticks out 1.5 m to the right
    walls = union_boundary([a, b])
    length = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]).sum()
    assert length == pytest.approx(8.0 + 2 * 1.5)


def test_free_space_clearance_and_line_of_sight():
    arena = load_scenario("thesis-3").build_arena()  # centre block 0.5 x 0.5 at the origin
    assert not arena.contains(np.array([[0.0, 0.0]]))[0]
    assert arena.clearance(np.array([[-0.5, 0.0]]))[0] == pytest.approx(0.25)
    assert arena.disc_collides(np.array([[-0.3, 0.0], [-0.5, 0.0]]), 0.1).tolist() == [True, False]
    assert arena.line_of_sight(np.array([[-0.5, 0.0], [-0.5, 0.5]]), np.array([[0.5, 0.0], [0.5, 0.5]])).tolist() == [
        False,
        True,
    ]
    blocked = arena.disc_move_blocked(np.array([[-0.5, 0.0], [-0.5, 0.5]]), np.array([[-0.34, 0.0], [-0.4, 0.5]]), 0.1)
    assert blocked.tolist() == [True, False]


def test_a_move_is_blocked_exactly_when_it_ends_against_a_wall_or_crosses_one():
    arena = Arena([SQUARE], [rectangle((0.0, 0.0), (0.02, 3.0))])  # a wall 2 cm thick across the room
    rng = np.random.default_rng(5)
    starts = rng.uniform(-1.8, 1.8, (4000, 2))
    starts = starts[arena.clearance(starts) >= 0.1]
    turn = rng.uniform(0.0, 2 * math.pi, len(starts))
    ends = starts + rng.uniform(0.0, 0.4, len(starts))[:, None] * np.column_stack((np.cos(turn), np.sin(turn)))
    against, crossed = arena.clearance(ends) < 0.1, ~arena.line_of_sight(starts, ends)
    expected = against | crossed
    crossing = crossed & ~against
    assert crossing.sum() > 20  # moves that end clear on the wall's other side are among them
    np.testing.assert_array_equal(arena.disc_move_blocked(starts, ends, 0.1), expected)


def test_truth_map_has_free_inside_walls_and_unknown_outside():
    arena = Arena([SQUARE])
    truth = arena.truth_map(0.05)
    assert truth.value_at(0.0, 0.0) == FREE
    assert truth.value_at(2.0, 0.3) == OCCUPIED
    assert truth.value_at(2.2, 0.3) == UNKNOWN
    free_area = np.count_nonzero(truth.pixels == FREE) * 0.05**2
    assert 15.0 < free_area <= 16.0
    wall_cells = np.count_nonzero(truth.pixels == OCCUPIED)
    assert 16.0 / 0.05 * 0.9 < wall_cells < 16.0 / 0.05 * 1.2


def test_polygon_helpers():
    hexagon = regular_polygon((0.0, 0.0), 2.5)
    assert hexagon[0] == pytest.approx([2.5, 0.0])
    inside = points_in_polygon(np.array([[0.0, 0.0], [2.4, 0.0], [0.0, 2.2], [0.0, 2.1]]), hexagon)
    assert inside.tolist() == [True, True, False, True]
    with pytest.raises(ArenaError):
        Arena([np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])])
    with pytest.raises(ArenaError):
        Arena([])
    with pytest.raises(GeometryError):
        Fan(0.0, 0.0, 5)
    assert len(union_boundary([SQUARE])) == 4
