import math

import numpy as np
import pytest

from exchange import AgentConfig
from sim.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario

APOTHEM = 2.5 * math.sqrt(3) / 2


def test_the_six_thesis_scenarios_and_their_unknown_frame_variants_are_built_in():
    thesis = [f"thesis-{n}" for n in range(1, 7)]
    assert builtin_scenarios() == sorted(thesis + ["thesis-1-unknown-frames", "thesis-4-unknown-frames"])
    for name in builtin_scenarios():
        scenario = load_scenario(name)
        assert scenario.name == name
        assert scenario.dt == 0.1
        assert len(set(p[2] for p in scenario.initial_poses.tolist())) == 1  # one heading for all
        scenario.build_arena()  # every robot starts clear
        assert scenario.lidar.beams == 505 and scenario.lidar.rate == 10.0
        assert scenario.proximity.max_range == 0.4
        assert scenario.grid.max_usable_range == 0.4


def test_a_variant_extends_its_scenario_and_changes_only_what_it_states(tmp_path):
    variant = load_scenario("thesis-4-unknown-frames")
    base = load_scenario("thesis-4")
    assert variant.protocol.frames == "unknown" and base.protocol.frames == "shared"
    assert variant.initial_poses.tolist() == base.initial_poses.tolist()
    assert variant.model_dump(exclude={"name", "description", "protocol"}) == base.model_dump(
        exclude={"name", "description", "protocol"}
    )
    (tmp_path / "a.yaml").write_text("extends: b.yaml\nname: a\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\nname: b\n")
    with pytest.raises(ScenarioError, match="levels of 'extends'"):
        load_scenario(tmp_path / "a.yaml")
    (tmp_path / "c.yaml").write_text("extends: thesis-9\nname: c\n")
    with pytest.raises(ScenarioError, match="no built-in scenario or file named 'thesis-9'"):
        load_scenario(tmp_path / "c.yaml")


def spacing(scenario: Scenario) -> np.ndarray:
    return np.diff(scenario.initial_poses[:, 1])


def test_thesis_parameters():
    s1, s2, s3, s4, s5, s6 = (load_scenario(f"thesis-{n}") for n in range(1, 7))
    for s, steps, threshold, robots in ((s1, 2000, 8, 5), (s2, 2000, 4, 5), (s3, 2000, 8, 5), (s4, 5000, 8, 5), (s5, 5000, 8, 5), (s6, 5000, 8, 10)):
        assert (s.steps, s.protocol.threshold, len(s.robots)) == (steps, threshold, robots)
    np.testing.assert_allclose(spacing(s1), 0.9)
    assert s1.arena == s2.arena and s1.robots == s2.robots
    assert s1.arena.rooms[0].radius == 2.5
    # simulation 3: same hexagon, 5 rectangles, x shifted by -0.5 m
    assert s3.arena.rooms == s1.arena.rooms and len(s3.arena.obstacles) == 5
    assert all(o.kind == "rectangle" for o in s3.arena.obstacles)
    np.testing.assert_allclose(s3.initial_poses[:, 0], s1.initial_poses[:, 0] - 0.5)
    np.testing.assert_allclose(s3.initial_poses[:, 1], s1.initial_poses[:, 1])
    # simulations 4-5: two rooms; 5 starts 5 m along y, 0.6 m apart, inside the first room
    np.testing.assert_allclose(s4.initial_poses, s1.initial_poses)
    assert len(s4.arena.rooms) == 3 and s4.arena == s5.arena
    np.testing.assert_allclose(s5.initial_poses[:, 1].mean(), s1.initial_poses[:, 1].mean() + 5.0)
    np.testing.assert_allclose(spacing(s5), 0.6)
    first_room = s5.arena.rooms[0]
    assert (np.abs(s5.initial_poses[:, 1] - first_room.centre[1]) < APOTHEM).all()
    # simulation 6: the obstacle hexagon doubled, 10 robots 0.45 m apart from y = -0.55 m
    assert s6.arena.rooms[0].radius == 5.0 and len(s6.arena.obstacles) == 5
    assert s6.initial_poses[0, 1] == pytest.approx(-0.55)
    np.testing.assert_allclose(spacing(s6), 0.45)


def test_yaml_round_trip(tmp_path):
    original = load_scenario("thesis-3")
    path = tmp_path / "mine.yaml"
    original.to_yaml(path)
    again = load_scenario(path)
    assert again == original
    assert again.to_yaml() == original.to_yaml()


def test_user_scenario_with_defaults(tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(
        "name: two\n"
        "arena: {rooms: [{kind: rectangle, size: [3, 2]}]}\n"
        "robots: [{pose: [-0.5, 0, 0]}, {name: scout, pose: [0.5, 0, 3.14]}]\n"
        "steps: 10\n"
    )
    s = load_scenario(path)
    assert [r.name for r in s.robots] == ["rvr0", "scout"]
    assert s.duration == pytest.approx(1.0)
    assert s.lidar.beams == 505 and s.protocol == AgentConfig()


@pytest.mark.parametrize(
    "text, message",
    [
        ("name: x\n: [\n", "bad.yaml"),
        ("- just\n- a list\n", "mapping"),
        ("name: x\narena: {rooms: []}\nrobots: [{pose: [0, 0, 0]}]\nsteps: 5\n", "rooms"),
        ("name: x\narena: {rooms: [{kind: rectangle, size: [2, 2]}]}\nrobots: [{pose: [0, 0, 0]}]\nsteps: 5\nlidra: {}\n", "lidra"),
    ],
)
def test_bad_files_raise_scenario_error(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_robots_must_start_clear():
    base = {"name": "x", "arena": {"rooms": [{"kind": "rectangle", "size": [2, 2]}]}, "steps": 5}
    outside = Scenario.from_dict({**base, "robots": [{"pose": [3, 0, 0]}]})
    with pytest.raises(ScenarioError, match="outside free space"):
        outside.build_arena()
    overlapping = Scenario.from_dict({**base, "robots": [{"pose": [0, 0, 0]}, {"pose": [0.1, 0, 0]}]})
    with pytest.raises(ScenarioError, match="overlapping"):
        overlapping.build_arena()
    with pytest.raises(ScenarioError, match="unique"):
        Scenario.from_dict({**base, "robots": [{"name": "a", "pose": [0, 0, 0]}, {"name": "a", "pose": [0.5, 0, 0]}]})


def test_unknown_name_is_a_clear_error():
    with pytest.raises(ScenarioError, match="thesis-1"):
        load_scenario("thesis-7")
