"""What one run measured, per robot, as plain JSON-ready numbers (the rows the tables average).

* protocol (Table 4.1): messages received, considered (inside ``max_distance``),
  accepted, rejected, sent;
* map consensus (Table 4.2): the share of the robot's orange global-map pixels
  that the local maps agree are free (``occupancy.metrics.orange_correspondence``);
* exploration (Table 4.3, arenas of two or more rooms): the rooms the robot
  entered, and whether its global map holds free space, received from others,
  in a room it never entered;
* beyond the thesis: the global and local maps against the true arena
  (``occupancy.metrics.score_map``) and the trajectory ATE of the pose
  estimate and of the raw wheel odometry (``graphslam.metrics``);
* with ``protocol.frames: unknown``, the peer frames each robot confirmed and
  their error (``sim.frame_measures``); every map and trajectory above is then
  scored after moving it from the robot's own frame into the true one.

Rooms for Table 4.3 are the scenario's room shapes at least half as large as
the largest: the thesis' arena has two hexagonal rooms, and the narrow passage
joining them is not a room.
"""

from __future__ import annotations

import math

import numpy as np

from common.geometry import point_segment_distances, points_in_polygon, polygon_edges
from graphslam.metrics import MetricsError, absolute_trajectory_error
from graphslam.trajectory import Trajectory
from occupancy.canvas import resample_onto
from occupancy.map_image import FREE, MapImage
from occupancy.metrics import free_cells, orange_correspondence, score_map
from sim.frame_measures import frame_measures, in_world_frame
from sim.runner import RobotRun, RunResult

#: A robot "received data about" a room when at least this share of the room's true free cells
#: is free in its global map but not in its own local map.
RECEIVED_ROOM_SHARE = 0.01
#: A robot "explored" a room when its true centre was this deep inside the room, out of every other room.
ROOM_ENTRY_DEPTH = 0.3


def polygon_area(vertices: np.ndarray) -> float:
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def table_rooms(rooms: list[np.ndarray]) -> list[np.ndarray]:
    """The rooms Table 4.3 counts (passages and corridors left out)."""
    if not rooms:
        return []
    largest = max(polygon_area(r) for r in rooms)
    return [r for r in rooms if polygon_area(r) >= 0.5 * largest]


def rooms_entered(truth: Trajectory, rooms: list[np.ndarray]) -> list[int]:
    """Indices of the rooms the true path entered (inside one room only, not near its edge)."""
    if len(truth.poses) == 0:
        return []
    xy = truth.poses[:, :2]
    inside = np.array([points_in_polygon(xy, room) for room in rooms]).reshape(len(rooms), -1)
    only_one = inside.sum(axis=0) == 1
    entered = []
    for k, room in enumerate(rooms):
        here = inside[k] & only_one
        if here.any():
            # depth: distance to the room's nearest edge
            depth = point_segment_distances(xy[here], polygon_edges(room)).min(axis=1)
            if (depth >= ROOM_ENTRY_DEPTH).any():
                entered.append(k)
    return entered


def received_room_data(robot: RobotRun, room: np.ndarray, truth_map: MapImage) -> bool:
    """Whether the robot's global map holds free cells of ``room`` that its own local map does not."""
    if robot.global_map is None:
        return False
    rows, cols = np.nonzero(truth_map.pixels == FREE)
    x, y = truth_map.cell_to_world(rows, cols)
    in_room = points_in_polygon(np.column_stack((x, y)), room)
    room_cells = int(in_room.sum())
    if room_cells == 0:
        return False
    global_free = free_cells(resample_onto(robot.global_map, truth_map))[rows, cols]
    own_free = (
        free_cells(resample_onto(robot.local_map, truth_map))[rows, cols]
        if robot.local_map is not None
        else np.zeros(len(rows), bool)
    )
    return int((in_room & global_free & ~own_free).sum()) >= RECEIVED_ROOM_SHARE * room_cells


def _ate(truth: Trajectory, estimate: Trajectory) -> float | None:
    try:
        return absolute_trajectory_error(truth, estimate, max_dt=1e-6).rmse
    except MetricsError:
        return None


def _clean(value):
    """NaN -> None, numpy scalars -> Python, for JSON."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if math.isnan(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def measure(result: RunResult) -> dict:
    """The run's numbers: one entry per robot plus the run's own (wall time, bus counts)."""
    origins = {r.robot_id: r.frame_origin for r in result.robots}
    in_world = [in_world_frame(r) for r in result.robots]
    local_maps = [r.local_map for r in in_world if r.local_map is not None]
    with_global = [r for r in in_world if r.global_map is not None]
    orange = (
        orange_correspondence(local_maps, [r.global_map for r in with_global]) if local_maps and with_global else []
    )
    orange_by_id = {r.robot_id: row for r, row in zip(with_global, orange)}
    rooms = table_rooms(result.rooms)
    robots = []
    for robot in in_world:
        p = robot.protocol
        entered = rooms_entered(robot.truth, rooms) if len(rooms) >= 2 else []
        unexplored = [k for k in range(len(rooms)) if k not in entered] if len(rooms) >= 2 else []
        robots.append(
            {
                "robot": robot.name,
                "slam_enabled": robot.slam_enabled,
                "removed_at_step": robot.removed_at_step,
                "received": p["received"],
                "considered": p["considered"],
                "accepted": p["accepted"],
                "rejected": p["rejected"],
                "maps_sent": p["maps_sent"],
                "first_accepted_stamp": p["first_accepted_stamp"],
                "orange_correspondence": orange_by_id.get(robot.robot_id),
                "rooms_entered": entered if len(rooms) >= 2 else None,
                "received_unexplored_room": (
                    any(received_room_data(robot, rooms[k], result.truth_map) for k in unexplored)
                    if len(rooms) >= 2
                    else None
                ),
                "global_vs_truth": score_map(robot.global_map, result.truth_map).as_dict() if robot.global_map else None,
                "local_vs_truth": score_map(robot.local_map, result.truth_map).as_dict() if robot.local_map else None,
                "ate_estimate": _ate(robot.truth, robot.estimate),
                "ate_odometry": _ate(robot.truth, robot.odometry),
                "blocked_steps": robot.blocked_steps,
                "frames": frame_measures(robot, origins),
            }
        )
    return _clean(
        {
            "scenario": result.scenario,
            "seed": result.seed,
            "settings": result.settings,
            "robots_count": len(result.robots),
            "rooms": len(rooms),
            "steps": result.steps,
            "duration_s": result.duration,
            "wall_time_s": result.wall_time,
            "cpu_time_s": result.cpu_time,
            "real_time_factor": result.real_time_factor,
            "bus": result.bus,
            "robots": robots,
        }
    )
