"""`graphslam swarm`: a multi-robot recording replayed through the same per-robot pipeline.

A source like the simulator: the logs (one per robot, or one ROS 2 bag with
``/<robot>/scan`` and ``/<robot>/odom`` topics) are merged by time and fed to
one ``SwarmNode`` per robot on an in-process bus. Robots meet when their pose
estimates are within the camera range (and, when a scenario gives the arena,
no wall lies between those estimates); then the seeing robot publishes its
global map. Node settings and initial poses come from a scenario when given;
without a scenario or a pose file, the ``initial_poses.yaml`` that ``--record``
writes beside the logs is used when it is there.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from common.files import write_json
from common.settings import ConfigError, read_yaml_mapping
from common.types import Odometry, Pose2, Scan
from exchange import InProcessBus
from graphslam.readers import LogError, open_log
from node.config import NodeConfig
from node.drive import Tick, drive
from node.live_state import RunFeed
from node.live_view import LiveView
from node.outputs import write_robot
from node.status_line import StatusLine
from node.swarm_node import SwarmNode
from sim.arena import Arena
from sim.scenario import load_scenario


class ReplayError(ValueError):
    """A recording that cannot be replayed as a swarm (no robots, unknown names, bad pose file)."""


def bag_robots(path: Path) -> list[str]:
    """Robot names of a bag with ``/<robot>/scan`` LaserScan topics."""
    from rosbags.highlevel import AnyReader

    try:
        with AnyReader([path]) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
    except Exception as exc:  # rosbags raises several unrelated types for unreadable bags
        raise ReplayError(f"{path}: {exc}") from None
    names = sorted(
        t.split("/")[1] for t, ty in topics.items() if ty == "sensor_msgs/msg/LaserScan" and t.count("/") == 2 and t.endswith("/scan")
    )
    if not names:
        raise ReplayError(f"{path}: no /<robot>/scan LaserScan topics")
    return names


def open_sources(logs: Sequence[Path]) -> dict[str, object]:
    """Robot name -> log reader: per-robot topics of one bag, or one log per robot named by its file stem."""
    if not logs:
        raise ReplayError("give at least one log")
    if len(logs) == 1 and (Path(logs[0]).is_dir() or Path(logs[0]).suffix in (".db3", ".mcap")):
        bag = Path(logs[0])
        return {name: open_log(bag, scan_topic=f"/{name}/scan", odom_topic=f"/{name}/odom") for name in bag_robots(bag)}
    names = [Path(p).name.split(".")[0] for p in logs]
    if len(set(names)) != len(names):
        raise ReplayError(f"logs must have distinct names (robot = file name), got {names}")
    return {name: open_log(p) for name, p in zip(names, logs)}


INITIAL_POSES = "initial_poses.yaml"


def recorded_initial_poses(logs: Sequence[Path]) -> Path | None:
    """The ``initial_poses.yaml`` written by ``--record`` beside the logs (or beside the bag), if any."""
    for log in logs:
        candidate = Path(log).parent / INITIAL_POSES
        if candidate.is_file():
            return candidate
    return None


def _initial_poses(names: list[str], path: Path | None, scenario_poses: dict[str, Pose2], strict: bool = True) -> dict[str, Pose2]:
    """Each robot's start: the file's, else the scenario's, else the origin; ``strict`` refuses names not replayed."""
    poses = dict(scenario_poses)
    if path is not None:
        try:
            data = read_yaml_mapping(path, "a mapping robot -> [x, y, theta]")
        except ConfigError as exc:
            raise ReplayError(str(exc)) from None
        for name, value in data.items():
            if not (isinstance(value, (list, tuple)) and len(value) == 3):
                raise ReplayError(f"{path}: {name}: expected [x, y, theta]")
            poses[str(name)] = Pose2(*map(float, value))
    unknown = sorted(set(poses) - set(names)) if path is not None and strict else []
    if unknown:
        raise ReplayError(f"initial poses for robots not in the recording: {unknown} (robots: {names})")
    return {name: poses.get(name, Pose2(0.0, 0.0, 0.0)) for name in names}


def _tagged(rid: int, reader) -> Iterator[tuple[float, int, Odometry | Scan]]:
    for item in reader:
        yield item.stamp, rid, item


def _merged(sources: dict[str, object]) -> Iterator[tuple[float, int, Odometry | Scan]]:
    """Every robot's items in one time order (ties: robot order)."""
    streams = [_tagged(rid, reader) for rid, reader in enumerate(sources.values())]
    yield from heapq.merge(*streams, key=lambda t: (t[0], t[1]))


def replay(
    logs: Sequence[Path],
    out: str | Path,
    initial_poses: Path | None = None,
    scenario: str | None = None,
    camera_range: float = 1.0,
    progress: bool = False,
    warn: Callable[[str], None] | None = None,
    view: LiveView | None = None,
) -> dict:
    """Replay ``logs`` as a swarm, write per-robot maps, trajectories and statistics; return the summary.

    ``warn`` hears about robots put at the origin for want of initial poses;
    ``progress`` shows a progress line on stderr, ``view`` the replay live."""
    sources = open_sources([Path(p) for p in logs])
    names = list(sources)
    node_config, arena, scenario_poses = NodeConfig(), None, {}
    if scenario is not None:
        world = load_scenario(scenario)
        node_config = world.node_config()
        arena = world.build_arena()
        scenario_poses = {r.name: Pose2(*r.pose) for r in world.robots}
    given = initial_poses
    if given is None and scenario is None:
        initial_poses = recorded_initial_poses(logs)
    if initial_poses is None and scenario is None and warn is not None:
        warn(f"no initial poses (no --initial-poses, --scenario or {INITIAL_POSES} beside the logs): every robot starts at 0,0,0")
    poses = _initial_poses(names, initial_poses, scenario_poses, strict=given is not None)
    bus = InProcessBus()
    nodes = [SwarmNode(i, node_config, bus.endpoint(i), poses[name]) for i, name in enumerate(names)]
    scans = [0] * len(nodes)
    last_stamp = 0.0
    feed = None if view is None else RunFeed(view, f"replay of {', '.join(names)}", names, nodes, unit="scans")
    status = StatusLine(progress)

    def ticks() -> Iterator[Tick]:
        nonlocal last_stamp
        for stamp, rid, item in _merged(sources):
            if isinstance(item, Scan):
                scans[rid] += 1
                last_stamp = stamp
                if feed is not None:
                    feed.update(sum(scans), stamp)
                if progress and sum(scans) % 100 == 0:
                    accepted = sum(node.maps_received_accepted()[1] for node in nodes)
                    status.show(f"{sum(scans)} scans of {len(nodes)} robots · {accepted} maps accepted · log t={stamp:.0f} s")
                yield Tick(stamp, [(rid, item)], lambda rid=rid: [rid] if _sees_another(rid, nodes, camera_range, arena) else [])
            else:
                yield Tick(stamp, [(rid, item)], list)

    with status:
        try:
            drive(nodes, bus, ticks())
        except LogError as exc:
            raise ReplayError(str(exc)) from None
    out = Path(out)
    summary: dict = {"logs": [str(p) for p in logs], "initial_poses": str(initial_poses) if initial_poses else scenario, "robots": {}}
    for rid, (name, node) in enumerate(zip(names, nodes)):
        node.refresh_local_map(last_stamp)  # the maps at the end of the recording
        robot = {"scans": scans[rid], "slam": node.summary(), "protocol": node.protocol_stats()}
        write_robot(out / name, node.local_map, node.global_map, node.trajectory(), robot)
        per_message = ("decisions", "ignored_messages")  # in the robot's own file only
        counts = {k: v for k, v in robot["protocol"].items() if k not in per_message}
        summary["robots"][name] = {**robot, "protocol": counts}
        node.close()
    if feed is not None:
        feed.finish()
    write_json(out / "summary.json", summary)
    return summary


def _sees_another(rid: int, nodes: list[SwarmNode], camera_range: float, arena: Arena | None) -> bool:
    me = nodes[rid].pose
    others = np.array([(n.pose.x, n.pose.y) for i, n in enumerate(nodes) if i != rid]).reshape(-1, 2)
    if not len(others):
        return False
    near = np.hypot(others[:, 0] - me.x, others[:, 1] - me.y) <= camera_range
    if arena is not None and near.any():
        mine = np.repeat([[me.x, me.y]], int(near.sum()), axis=0)
        return bool(arena.line_of_sight(mine, others[near]).any())
    return bool(near.any())
