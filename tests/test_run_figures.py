"""What a run's map-style figures, exchange timeline and animation show, checked on a real tiny run."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from PIL import Image

from occupancy.map_image import FREE, OCCUPIED, UNKNOWN
from occupancy.render import FIGURE_LONG_SIDE, fit_scale
from sim.animation import FrameRecorder, frame_interval, render_frame, tile_scale, write_animation
from sim.map_figures import position_at, robot_colours, robot_map_figure, sender_markers, truth_figure
from sim.runner import run
from sim.timeline import timeline_figure, write_timeline
from tests.tiny_swarm import tiny_spec

INTERVAL = 5.0


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """Three robots for 40 s in the tiny room, snapshots every 5 s."""
    frames = FrameRecorder(INTERVAL)
    result = run(tiny_spec(tmp_path_factory.mktemp("tiny"), robots=3, steps=400), seed=3, frames=frames)
    assert any(r.protocol["decisions"] for r in result.robots), "the tiny swarm exchanged no maps"
    return result, frames.frames


def _read(path):
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, f"{path} is not a readable PNG"
    return image


def _pixel(image, scale, top, x, y):
    """Figure row, column of world point x, y on ``image`` drawn ``scale`` px per cell from row ``top``."""
    col = (np.asarray(x) - image.origin_x) / image.resolution * scale
    row = (image.height - (np.asarray(y) - image.origin_y) / image.resolution) * scale
    return (top + np.floor(row)).astype(int), np.floor(col).astype(int)


def _map_top(figure, image, scale):
    """The row where the map starts (below the title band): where most cell centres show the map's grey."""
    rows, cols = np.mgrid[0 : image.height, 0 : image.width]
    grey = image.pixels[rows, cols]
    centres = scale * rows + scale // 2, scale * cols + scale // 2

    def matches(top):
        return int((figure[top + centres[0], centres[1], 0] == grey).sum())

    return max(range(0, figure.shape[0] - scale * image.height + 1), key=matches)


def _share(figure, top, scale, image, level, bgr):
    cells = np.argwhere(image.pixels == level)
    values = figure[top + scale * cells[:, 0] + scale // 2, scale * cells[:, 1] + scale // 2]
    return (values == bgr).all(axis=1).mean()


def test_robot_figure_shows_walls_free_unknown_its_trajectory_and_its_senders(tiny_run, tmp_path):
    result, _ = tiny_run
    robot = max(result.robots, key=lambda r: len(r.protocol["decisions"]))
    image = robot.global_map
    figure = _read(robot_map_figure(robot, result.robots, image, "global", tmp_path / "g.png"))
    scale = fit_scale(image)
    assert max(figure.shape[:2]) >= FIGURE_LONG_SIDE and max(image.width, image.height) * scale >= FIGURE_LONG_SIDE
    top = _map_top(figure, image, scale)
    assert top > 10 and (figure[:top] < 100).all(axis=2).any()  # a title band above
    # the map's own grey levels: walls black, free white, unknown grey (a few cells lie under drawings)
    for level in (OCCUPIED, FREE, UNKNOWN):
        if (image.pixels == level).any():
            assert _share(figure, top, scale, image, level, (level,) * 3) > 0.8, f"grey level {level}"
    colour = robot_colours(result.robots)[robot.robot_id]
    xy = robot.estimate.poses[:, :2]
    rows, cols = _pixel(image, scale, top, xy[:, 0], xy[:, 1])
    # the trajectory in the robot's colour, through every pose (within a pixel: the line is drawn on a sub-pixel grid)
    near = [(figure[r - 1 : r + 2, c - 1 : c + 2] == colour).all(axis=2).any() for r, c in zip(rows, cols)]
    assert np.mean(near) > 0.95
    for y, x in ((rows[0], cols[0]), (rows[-1], cols[-1])):  # start disc, end square: wider than the line
        assert (figure[y - 3 : y + 4, x - 3 : x + 4] == colour).all(axis=2).sum() >= 30
    markers = sender_markers(robot, result.robots)
    assert len(markers) == len(robot.protocol["decisions"])
    by_id = {r.robot_id: r for r in result.robots}
    for marker, decision in zip(markers, robot.protocol["decisions"]):
        sender = by_id[decision["source"]]
        assert (marker.x, marker.y) == position_at(sender.estimate, decision["stamp"])
        assert marker.colour == robot_colours(result.robots)[sender.robot_id] and marker.filled == decision["accepted"]
        y, x = _pixel(image, scale, top, marker.x, marker.y)
        assert (figure[y - 8 : y + 9, x - 8 : x + 9] == marker.colour).all(axis=2).any()
    footer = figure[top + scale * image.height :]
    assert (footer == 0).all(axis=2).sum(axis=1).max() >= 30  # the scale bar, below the map


def test_truth_figure_has_every_true_trajectory(tiny_run, tmp_path):
    result, _ = tiny_run
    figure = _read(truth_figure(result, tmp_path / "truth.png"))
    truth = result.truth_map
    scale = fit_scale(truth)
    assert max(figure.shape[:2]) >= FIGURE_LONG_SIDE
    top = _map_top(figure, truth, scale)
    assert _share(figure, top, scale, truth, OCCUPIED, (0, 0, 0)) > 0.8  # the walls, black
    for robot, colour in zip(result.robots, robot_colours(result.robots).values()):
        rows, cols = _pixel(truth, scale, top, robot.truth.poses[:, 0], robot.truth.poses[:, 1])
        assert (figure[rows, cols] == colour).all(axis=1).mean() > 0.5, f"{robot.name}'s true trajectory"


def test_timeline_has_a_row_per_robot_with_every_decision_and_the_threshold(tiny_run, tmp_path):
    result, _ = tiny_run
    figure = timeline_figure(result)
    axes = figure.axes
    assert len(axes) == len(result.robots)
    for ax, robot in zip(axes, result.robots):
        assert ax.get_title(loc="left").startswith(f"{robot.name}:")
        shown = {c.get_gid(): c.get_offsets() for c in ax.collections}
        decisions = robot.protocol["decisions"]
        for kind, keep in (("accepted", lambda d: d["accepted"] and d["rmsd"] is not None),
                           ("rejected", lambda d: not d["accepted"]), ("first", lambda d: d["rmsd"] is None)):
            expected = [(d["stamp"], d["rmsd"] or 0.0) for d in decisions if keep(d)]
            got = shown.get(kind, np.zeros((0, 2)))
            np.testing.assert_allclose(np.asarray(got).reshape(-1, 2), np.asarray(expected).reshape(-1, 2))
        assert len(shown.get("ignored", [])) == len(robot.protocol["ignored_messages"])
        assert len(robot.protocol["ignored_messages"]) + len(decisions) == robot.protocol["received"]
        (threshold,) = [line for line in ax.lines if line.get_gid() == "threshold"]
        assert set(threshold.get_ydata()) == {result.threshold}
    png = _read(write_timeline(result, tmp_path / "timeline.png"))
    assert max(png.shape[:2]) >= FIGURE_LONG_SIDE


@pytest.mark.parametrize("fleet", [1, 3, 20])
def test_timeline_legend_titles_and_labels_stay_inside_and_apart(tiny_run, fleet):
    """The margins are fixed, not laid out: the legend must still clear the first row's title, and no text
    may leave the figure, whether the legend has one row or five."""
    result, _ = tiny_run
    robots = [dataclasses.replace(result.robots[i % len(result.robots)], robot_id=i, name=f"rvr{i}") for i in range(fleet)]
    figure = timeline_figure(dataclasses.replace(result, robots=robots))
    FigureCanvasAgg(figure).draw()  # a Figure without pyplot has no renderer until a canvas draws it
    renderer = figure.canvas.get_renderer()
    page = figure.bbox
    (legend,) = figure.legends
    box = legend.get_window_extent(renderer)
    first = figure.axes[0].get_tightbbox(renderer)  # the row with its title and tick labels
    assert box.y0 >= first.y1 - 1, "the legend overlaps the first row"
    for ax in figure.axes:
        tight = ax.get_tightbbox(renderer)
        assert page.x0 <= tight.x0 and tight.x1 <= page.x1 and page.y0 <= tight.y0 and tight.y1 <= page.y1
    for upper, lower in zip(figure.axes, figure.axes[1:]):
        assert lower.get_tightbbox(renderer).y1 <= upper.get_window_extent(renderer).y0 + 1, "a row's title overlaps the row above"
    assert page.x0 <= box.x0 and box.x1 <= page.x1 and box.y1 <= page.y1


def test_frames_are_taken_every_interval_and_leave_the_run_unchanged(tiny_run, tmp_path):
    result, frames = tiny_run
    assert [f.stamp for f in frames] == pytest.approx([0.1 + INTERVAL * i for i in range(len(frames))], abs=0.11)
    assert len(frames) == math.floor(result.duration / INTERVAL) + 1  # from the first step to the last
    known = [0 if f.global_maps[0] is None else int((f.global_maps[0].pixels != UNKNOWN).sum()) for f in frames]
    assert known[-1] > 2 * max(known[0], 1)  # the global map grows
    plain = run(tiny_spec(tmp_path, robots=3, steps=400), seed=3)
    assert [r.protocol["decisions"] for r in plain.robots] == [r.protocol["decisions"] for r in result.robots]
    np.testing.assert_array_equal(plain.robots[1].estimate.poses, result.robots[1].estimate.poses)
    assert frame_interval(200.0) == 2.0 and frame_interval(3000.0) == 20.0


def test_animation_gif_shows_the_robots_moving(tiny_run, tmp_path):
    result, frames = tiny_run
    path = write_animation(result, frames, tmp_path / "run.gif")
    gif = Image.open(path)
    assert gif.n_frames == len(frames) and max(gif.size) >= FIGURE_LONG_SIDE
    scale = tile_scale(result)
    truth = result.truth_map
    colour = robot_colours(result.robots)[0]
    rgb = np.array(colour[::-1])
    rendered = render_frame(result, frames[-1], scale)
    assert rendered.shape[1::-1] == gif.size
    gif.seek(gif.n_frames - 1)
    last = np.asarray(gif.convert("RGB")).astype(int)
    top = _map_top(rendered, truth, scale)
    y, x = _pixel(truth, scale, top, frames[-1].truth[0].x, frames[-1].truth[0].y)
    # robot 0 where it truly is at the end, in its exact colour (the GIF palette holds every robot's)
    assert (last[y - 2 : y + 3, x - 2 : x + 3] == rgb).all(axis=2).any()
    gif.seek(0)
    first = np.asarray(gif.convert("RGB")).astype(int)
    assert not (first[y - 2 : y + 3, x - 2 : x + 3] == rgb).all(axis=2).any()  # it was elsewhere
    with pytest.raises(ValueError, match="no frames"):
        write_animation(result, [], tmp_path / "empty.gif")
    with pytest.raises(ValueError, match="positive"):
        FrameRecorder(0.0)


def test_a_removed_robot_leaves_the_arena_and_its_removal_is_on_the_timeline(tmp_path):
    frames = FrameRecorder(INTERVAL)
    result = run(tiny_spec(tmp_path, robots=2, steps=200, faults={"remove": {"rvr0": 100}}), seed=1, frames=frames)
    (removed,) = [line for line in timeline_figure(result).axes[0].lines if line.get_gid() == "removed"]
    assert set(removed.get_xdata()) == {10.0}  # step 100 of 0.1 s
    scale = tile_scale(result)
    colour = robot_colours(result.robots)[0]
    tile_w = scale * result.truth_map.width
    before, after = (render_frame(result, frames.frames[i], scale)[:, :tile_w] for i in (1, -1))
    assert (before == colour).all(axis=2).any() and not (after == colour).all(axis=2).any()
