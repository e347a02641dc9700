"""Map-style figures of a run, for people: each robot's local and global map, and the true arena.

Unlike the thesis-palette figures (``sim.figures``), these keep the map's own
grey levels: walls black, free white, unknown grey. On a robot's maps: its
estimated trajectory from start (disc) to end (square), and where each robot it
got a map from was (that robot's own estimate at the message's send time) – a
filled disc when the map was accepted, a ring when rejected. On the true arena:
every robot's true trajectory. Each robot keeps one colour in every figure.
With ``frames: unknown`` a robot's maps are drawn in its own frame (senders
placed there through the true start poses), and once more moved into the true
frame (``<robot>_global_map_in_truth_frame.png``) for comparison with truth.png.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graphslam.trajectory import Trajectory
from occupancy.map_image import MapImage
from occupancy.render import BGR, Marker, render_png, trajectory_colours
from sim.frame_measures import has_own_frame, in_world_frame
from sim.runner import RobotRun, RunResult


def robot_colours(robots: list[RobotRun]) -> dict[int, BGR]:
    """One colour per robot id, the same in every figure of a run."""
    return {r.robot_id: c for r, c in zip(robots, trajectory_colours(len(robots)))}


def position_at(trajectory: Trajectory, stamp: float) -> tuple[float, float]:
    """x, y of ``trajectory`` at ``stamp``, interpolated (held at the ends; NaN when empty)."""
    if len(trajectory.stamps) == 0:
        return float("nan"), float("nan")
    return (
        float(np.interp(stamp, trajectory.stamps, trajectory.poses[:, 0])),
        float(np.interp(stamp, trajectory.stamps, trajectory.poses[:, 1])),
    )


def sender_markers(robot: RobotRun, robots: list[RobotRun]) -> list[Marker]:
    """One marker per gate decision of ``robot``: where its sender was, accepted (disc) or rejected (ring)."""
    by_id = {r.robot_id: r for r in robots}
    colours = robot_colours(robots)
    markers = []
    for decision in robot.protocol.get("decisions", []):
        sender = by_id.get(decision["source"])
        if sender is None:
            continue
        position = np.array([position_at(sender.estimate, decision["stamp"])])
        x, y = robot.frame_origin.inverse().compose(sender.frame_origin).transform_points(position)[0]
        verdict = "accepted" if decision["accepted"] else "rejected"
        markers.append(Marker(x, y, f"{sender.name}, map {verdict}", colours[sender.robot_id], decision["accepted"]))
    return markers


def robot_map_figure(robot: RobotRun, robots: list[RobotRun], image: MapImage, kind: str, path: str | Path) -> Path:
    """``robot``'s ``kind`` ("local" or "global") map ``image`` with its trajectory and its senders' positions."""
    counts = robot.protocol
    title = (
        f"{robot.name} {kind} map: {counts.get('received', 0)} maps received, "
        f"{counts.get('accepted', 0)} accepted, {counts.get('rejected', 0)} rejected"
    )
    return render_png(
        image,
        path,
        {robot.name: robot.estimate.poses[:, :2]},
        scale=None,
        colours={robot.name: robot_colours(robots)[robot.robot_id]},
        markers=sender_markers(robot, robots),
        title=title,
    )


def truth_figure(result: RunResult, path: str | Path) -> Path:
    """The true arena with every robot's true trajectory."""
    colours = robot_colours(result.robots)
    return render_png(
        result.truth_map,
        path,
        {r.name: r.truth.poses[:, :2] for r in result.robots},
        scale=None,
        colours={r.name: colours[r.robot_id] for r in result.robots},
        title=f"{result.scenario} seed {result.seed}: true arena and true trajectories",
    )


def write_map_figures(result: RunResult, folder: str | Path) -> list[Path]:
    """Every robot's local and global map figure and the true arena into ``folder``."""
    folder = Path(folder)
    written = [truth_figure(result, folder / "truth.png")]
    for robot in result.robots:
        for kind, image in (("local", robot.local_map), ("global", robot.global_map)):
            if image is not None:
                path = folder / f"{robot.name}_{kind}_map.png"
                written.append(robot_map_figure(robot, result.robots, image, kind, path))
    if any(has_own_frame(r) for r in result.robots):
        in_world = [in_world_frame(r) for r in result.robots]
        for robot in in_world:
            if robot.global_map is not None:
                path = folder / f"{robot.name}_global_map_in_truth_frame.png"
                written.append(robot_map_figure(robot, in_world, robot.global_map, "global (true frame)", path))
    return written
