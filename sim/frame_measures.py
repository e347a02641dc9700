"""Runs with ``protocol.frames: unknown``: each robot's results in the true frame, and how well it found its peers.

A robot's maps and pose estimate are in its own frame (its start pose is its
origin); ``RobotRun.frame_origin`` is that start pose in the world, so
``in_world_frame`` puts them where the truth is before any map or trajectory is
scored. With ``frames: shared`` the origin is the identity and nothing moves.

For each ordered pair (i, j) where robot i's camera saw robot j at least once
("met"), ``frame_measures`` reports whether i confirmed j's frame, how long after
the first sighting, and the error of every confirmation against the true
``T_ij = origin_i⁻¹ ∘ origin_j``. A confirmation is false when it is off by more
than ``FALSE_TRANSLATION`` or ``FALSE_ROTATION``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from common.types import Pose2
from graphslam.trajectory import Trajectory
from occupancy.map_image import MapImage
from occupancy.transform import transform_map
from sim.runner import RobotRun

FALSE_TRANSLATION = 0.2  # m
FALSE_ROTATION = math.radians(5.0)


def has_own_frame(robot: RobotRun) -> bool:
    """Whether the robot's results are in its own frame, not the world's (``frames: unknown``)."""
    origin = robot.frame_origin
    return (origin.x, origin.y, origin.theta) != (0.0, 0.0, 0.0)


def in_world_frame(robot: RobotRun) -> RobotRun:
    """``robot`` with its maps and pose estimate moved from its own frame into the world's."""
    if not has_own_frame(robot):
        return robot
    origin = robot.frame_origin

    def moved(image: MapImage | None) -> MapImage | None:
        return None if image is None else transform_map(image, origin)

    return replace(
        robot,
        local_map=moved(robot.local_map),
        global_map=moved(robot.global_map),
        estimate=estimate_in_world(robot),
        frame_origin=Pose2(0.0, 0.0, 0.0),
    )


def estimate_in_world(robot: RobotRun) -> Trajectory:
    """The robot's pose estimate in the world's frame."""
    origin, poses = robot.frame_origin, robot.estimate.poses
    if len(poses) and has_own_frame(robot):
        xy = origin.transform_points(poses[:, :2])
        theta = np.mod(poses[:, 2] + origin.theta + math.pi, 2.0 * math.pi) - math.pi
        poses = np.column_stack((xy, theta))
    return Trajectory(robot.estimate.stamps, poses)


def frame_error(estimate: Pose2, truth: Pose2) -> tuple[float, float]:
    """Translation (m) and absolute rotation (rad) error of an estimated peer frame."""
    error = truth.between(estimate)
    return math.hypot(error.x, error.y), abs(error.theta)


def frame_measures(robot: RobotRun, origins: dict[int, Pose2]) -> dict | None:
    """How robot ``robot`` found the frames of the peers it met (None with ``frames: shared``).

    ``origins``: every robot's frame origin in the world, by id.
    """
    frames = robot.protocol.get("frames")
    if frames is None:
        return None
    confirmations: dict[int, list[dict]] = {}
    for event in robot.protocol.get("frame_confirmations", []):
        confirmations.setdefault(int(event["source"]), []).append(event)
    peers = {}
    for peer, first_seen in sorted(robot.met.items()):
        truth = origins[robot.robot_id].inverse().compose(origins[peer])
        events = confirmations.get(peer, [])
        errors = [frame_error(Pose2(e["x"], e["y"], e["theta"]), truth) for e in events]
        final = errors[-1] if errors else (None, None)
        peers[str(peer)] = {
            "met_at": first_seen,
            "confirmed": bool(events),
            "time_to_confirmation": events[0]["stamp"] - first_seen if events else None,
            "confirmations": len(events),
            "false_confirmations": sum(t > FALSE_TRANSLATION or r > FALSE_ROTATION for t, r in errors),
            "error_m": final[0],
            "error_deg": math.degrees(final[1]) if final[1] is not None else None,
        }
    return {
        "pairs_met": len(peers),
        "pairs_confirmed": sum(p["confirmed"] for p in peers.values()),
        "false_confirmations": sum(p["false_confirmations"] for p in peers.values()),
        "withdrawals": frames.get("withdrawals", 0),
        "outliers": frames.get("outliers", 0),
        "peers": peers,
    }


def summarise_frames(robots: list[dict]) -> dict | None:
    """The frame-alignment row of a group of runs' robot measures (None when none ran ``frames: unknown``)."""
    measured = [r["frames"] for r in robots if r.get("frames")]
    if not measured:
        return None
    peers = [p for m in measured for p in m["peers"].values()]
    confirmed = [p for p in peers if p["confirmed"]]

    def median(key: str) -> float | None:
        values = [p[key] for p in confirmed if p[key] is not None]
        return float(np.median(values)) if values else None

    return {
        "pairs_met": len(peers),
        "pairs_confirmed": len(confirmed),
        "confirmed_pct": 100.0 * len(confirmed) / len(peers) if peers else None,
        "false_confirmations": sum(p["false_confirmations"] for p in peers),
        "median_time_to_confirmation_s": median("time_to_confirmation"),
        "median_error_m": median("error_m"),
        "median_error_deg": median("error_deg"),
        "max_error_m": max((p["error_m"] for p in confirmed if p["error_m"] is not None), default=None),
        "withdrawals": sum(m["withdrawals"] for m in measured),
        "outliers": sum(m["outliers"] for m in measured),
    }
