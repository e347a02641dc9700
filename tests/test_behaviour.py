import math

import numpy as np
import pytest

from node.behaviour import BehaviourConfig, RandomWalk

ANGLES = 2 * math.pi * np.arange(8) / 8  # sensor 0 forward, 2 left, 6 right
DT = 0.1
CLEAR = np.full((1, 8), np.inf)


def walker(seed=0, count=1, **config) -> RandomWalk:
    return RandomWalk(BehaviourConfig(**config), count, ANGLES, np.random.default_rng(seed))


def test_drives_straight_while_nothing_is_ahead():
    walk = walker()
    side = CLEAR.copy()
    side[0, 2] = 0.01  # a wall close on the left does not count
    for readings in (CLEAR, side):
        speed, turn = walk.command(readings, DT)
        assert speed[0] == pytest.approx(0.15) and turn[0] == 0.0


def test_an_obstacle_ahead_starts_a_random_turn_in_place_then_straight_again():
    walk = walker(seed=1)
    ahead = CLEAR.copy()
    ahead[0, 1] = 0.05  # the front-left sensor is within the threshold
    speed, turn = walk.command(ahead, DT)
    assert speed[0] == 0.0 and abs(turn[0]) == pytest.approx(math.pi / 2)
    turned = turn[0] * DT
    for _ in range(100):
        speed, turn = walk.command(CLEAR, DT)
        if speed[0] > 0:
            break
        assert speed[0] == 0.0
        turned += turn[0] * DT
    assert speed[0] > 0
    assert math.pi / 4 <= abs(turned) <= math.pi + 1e-9


def test_turn_angles_cover_both_sides_within_the_configured_range():
    walk = walker(seed=2, count=400)
    ahead = np.full((400, 8), np.inf)
    ahead[:, 0] = 0.0
    walk.command(ahead, DT)
    total = walk.turn_left + np.sign(walk.turn_left) * math.pi / 2 * DT  # the first step already turned
    assert (np.abs(total) >= math.pi / 4 - 1e-9).all() and (np.abs(total) <= math.pi + 1e-9).all()
    assert 0.35 < (total > 0).mean() < 0.65


def test_same_seed_same_choices():
    ahead = CLEAR.copy()
    ahead[0, 0] = 0.0
    a, b = walker(seed=5), walker(seed=5)
    a.command(ahead, DT)
    b.command(ahead, DT)
    assert a.turn_left[0] == b.turn_left[0]


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        BehaviourConfig(turn_min=2.0, turn_max=1.0)
    with pytest.raises(ValueError):
        RandomWalk(BehaviourConfig(avoidance_half_angle=0.1), 1, np.array([math.pi / 2]), np.random.default_rng())
