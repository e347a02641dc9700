"""What the live view shows of a run, taken in the thread that drives its nodes.

A ``RunFeed`` sits in a driving loop (the simulator's, the log replay's, the
robot's main loop) and is told every step how far the run is. It builds a
snapshot only when the view has a client waiting (one flag test per step
otherwise), in the driving thread, so no other thread ever touches a node.
A snapshot holds poses, trajectories, the protocol's counts and decisions, and
*references* to the current map images (``MapImage`` is never changed in
place); the PNGs are rendered later, in the server thread, only when asked for.

Nothing from a configuration goes into a snapshot, so no key can leave the process.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from common.types import Pose2
from node.swarm_node import SwarmNode
from occupancy.map_image import MapImage
from occupancy.render import fit_scale, render_map

if TYPE_CHECKING:
    from node.live_view import LiveView

MAP_KINDS = ("local", "global")
#: decisions listed per run (the counts cover all of them)
LAST_DECISIONS = 30
#: trajectory vertices kept per robot in the JSON state
TRAJECTORY_POINTS = 400
#: long side a map PNG is scaled up to, whole cells only
PNG_LONG_SIDE = 320


@dataclass(frozen=True, eq=False)
class RobotSnapshot:
    robot_id: int
    name: str
    pose: Pose2 | None
    trajectory: np.ndarray  # N×2 world x, y of every fed scan
    maps: dict[str, MapImage | None]  # "local" (L), "global" (G)
    map_serials: dict[str, int]  # per kind, counts the map objects seen: a new one, a new number
    protocol: dict  # exchange.AgentStats.to_dict()


@dataclass(frozen=True, eq=False)
class RunSnapshot:
    title: str
    step: int
    total: int | None  # steps of the run; None when unknown (a replay, a robot)
    unit: str  # what ``step`` counts
    stamp: float  # the run's clock [s]
    finished: bool
    robots: list[RobotSnapshot]
    extra: dict = field(default_factory=dict)  # mode-specific: a robot's devices and scan rate


class RunFeed:
    """One run's side of a ``LiveView``; every method is called from the thread that drives ``nodes``."""

    def __init__(
        self,
        view: LiveView,
        title: str,
        names: Sequence[str],
        nodes: Sequence[SwarmNode],
        total: int | None = None,
        extra: Callable[[], dict] | None = None,
        unit: str = "steps",
    ) -> None:
        self._view = view
        self._names = list(names)
        self._nodes = list(nodes)
        self._extra = extra
        self._title, self._total, self._unit = title, total, unit
        self._step, self._stamp = 0, 0.0
        self._serials: dict[tuple[int, str], tuple[MapImage | None, int]] = {}  # the last map object seen, its number
        self._index = view.add_run(self._snapshot(False))

    def update(self, step: int, stamp: float) -> None:
        """Called every step: cheap unless a client waits for the state."""
        self._step, self._stamp = step, stamp
        if self._view.wanted:
            self._view.publish(self._index, self._snapshot(False))

    def finish(self) -> None:
        """The run is over: its last state stays on the page."""
        self._view.publish(self._index, self._snapshot(True), done=True)

    def _snapshot(self, finished: bool) -> RunSnapshot:
        robots = [self._robot(rid, name, node) for rid, (name, node) in enumerate(zip(self._names, self._nodes))]
        extra = self._extra() if self._extra is not None else {}
        return RunSnapshot(self._title, self._step, self._total, self._unit, self._stamp, finished, robots, extra)


    def _robot(self, rid: int, name: str, node: SwarmNode) -> RobotSnapshot:
        xy = np.array([(p.x, p.y) for _, p in node.trajectory()], float).reshape(-1, 2)
        maps = {"local": node.local_map, "global": node.global_map}
        serials = {}
        for kind, image in maps.items():
            last, serial = self._serials.get((rid, kind), (None, 0))
            if image is not last:
                serial += 1
                self._serials[rid, kind] = (image, serial)
            serials[kind] = serial
        return RobotSnapshot(node.robot_id, name, node.pose, xy, maps, serials, node.protocol_stats())


def map_version(robot: RobotSnapshot, kind: str) -> str | None:
    """A token that changes whenever the map's PNG would: the map object and the trajectory drawn on it."""
    return None if robot.maps.get(kind) is None else f"{robot.map_serials[kind]}-{len(robot.trajectory)}"


def run_json(index: int, run: RunSnapshot) -> dict:
    """The JSON state of one run (map images as URLs)."""
    names = {robot.robot_id: robot.name for robot in run.robots}
    robots, decisions = [], []
    for rid, robot in enumerate(run.robots):
        stats = robot.protocol
        maps = {}
        for kind in MAP_KINDS:
            version = map_version(robot, kind)
            maps[kind] = None if version is None else f"map/{index}/{rid}/{kind}.png?v={version}"
        for d in stats["decisions"][-LAST_DECISIONS:]:
            decisions.append({"robot": robot.name, "from": names.get(d["source"], f"robot {d['source']}"), **d})
        robots.append({
            "name": robot.name,
            "pose": None if robot.pose is None else [robot.pose.x, robot.pose.y, robot.pose.theta],
            "trajectory": _thinned(robot.trajectory).round(3).tolist(),
            "maps": maps,
            "protocol": {k: stats[k] for k in ("maps_sent", "received", "considered", "accepted", "rejected")},
        })
    decisions.sort(key=lambda d: d["stamp"])
    return {
        "id": index,
        "title": run.title,
        "step": run.step,
        "total": run.total,
        "unit": run.unit,
        "time_s": round(run.stamp, 3),
        "finished": run.finished,
        "robots": robots,
        "decisions_total": sum(len(r.protocol["decisions"]) for r in run.robots),
        "decisions": decisions[-LAST_DECISIONS:],
        **run.extra,
    }


def _thinned(xy: np.ndarray) -> np.ndarray:
    if len(xy) <= TRAJECTORY_POINTS:
        return xy
    keep = np.unique(np.linspace(0, len(xy) - 1, TRAJECTORY_POINTS).round().astype(int))
    return xy[keep]


def render_robot_map(robot: RobotSnapshot, kind: str) -> bytes | None:
    """PNG of one robot's map with its trajectory (start disc, end square) and a scale bar; None without that map."""
    image = robot.maps.get(kind)
    if image is None:
        return None
    trajectories = {robot.name: robot.trajectory} if len(robot.trajectory) >= 2 else None
    bgr = render_map(image, trajectories, scale=min(8, fit_scale(image, PNG_LONG_SIDE)), legend=False)
    ok, encoded = cv2.imencode(".png", bgr)
    return encoded.tobytes() if ok else None
