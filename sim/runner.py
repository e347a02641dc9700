"""One simulated swarm run: a scenario's world, one ``SwarmNode`` per robot, one in-process bus.

Each world step is one tick of ``node.drive``: every active robot's odometry and
lidar sweep go to its node (which feeds every ``swarm.slam_every``-th sweep to
its pose source, shares the pose and refreshes the local map when due); the bus
delivers what is due; every robot whose camera sees another robot publishes
its global map (at most once per ``swarm.publish_interval``). The simulator
stays a source: SLAM and protocol live in the nodes.

With ``protocol.frames: unknown`` every node starts at its own origin (its
frame is its true start pose, which ``RobotRun.frame_origin`` keeps for the
measures) and its camera's sightings go to its node for the frame alignment.

Determinism: the world and the bus draw from generators seeded with the run's
seed; the agents' epochs (the wall clock at start) only order messages and
never change a decision, so the same seed gives the same numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from common.types import Odometry, Pose2, Scan
from exchange import InProcessBus
from graphslam.trajectory import Trajectory
from node.drive import Tick, drive
from node.live_state import RunFeed
from node.live_view import LiveView
from node.swarm_node import SwarmNode
from occupancy.map_image import MapImage
from sim.scenario import Scenario
from sim.world import World


class Recorder(Protocol):
    """Receives every robot's sensor stream and true pose, its SLAM poses and its maps (see ``sim.record``)."""

    def add(self, robot: str, odometry: Odometry, scan: Scan | None, truth: Pose2 | None = None) -> None: ...

    def add_estimate(self, robot: str, stamp: float, pose: Pose2, covariance: np.ndarray | None) -> None: ...

    def add_maps(self, robot: str, stamp: float, local_map: MapImage | None, global_map: MapImage | None) -> None: ...


class FrameSink(Protocol):
    """Takes snapshots of the swarm while it runs (see ``sim.animation.FrameRecorder``)."""

    def due(self, stamp: float) -> bool: ...

    def add(self, stamp: float, truth: list[Pose2], estimates: list[Pose2], global_maps: list[MapImage | None]) -> None: ...


@dataclass(eq=False)
class RobotRun:
    """One robot's end state and history."""

    robot_id: int
    name: str
    slam_enabled: bool
    removed_at_step: int | None
    local_map: MapImage | None
    global_map: MapImage | None
    estimate: Trajectory  # pose estimates at the SLAM-fed scans
    truth: Trajectory  # true poses at the same stamps
    odometry: Trajectory  # raw wheel-odometry poses at the same stamps
    protocol: dict  # exchange.AgentStats.to_dict()
    slam: dict | None  # GraphSlam/DeadReckoning summary
    blocked_steps: int
    frame_origin: Pose2 = Pose2(0.0, 0.0, 0.0)  # the robot's frame (its maps, its estimate) in the world: its start pose
    # with frames: unknown, the origin with frames: shared
    met: dict[int, float] = field(default_factory=dict)  # peer id -> first time the camera saw it (s)


@dataclass(eq=False)
class RunResult:
    scenario: str
    seed: int
    settings: dict  # swarm settings and faults as given
    steps: int
    duration: float  # simulated seconds
    wall_time: float
    cpu_time: float  # this process's CPU seconds (the wall time also counts other load on the machine)
    robots: list[RobotRun]
    truth_map: MapImage
    rooms: list[np.ndarray] = field(default_factory=list)  # room polygons (vertices), for table 4.3
    bus: dict = field(default_factory=dict)
    threshold: float | None = None  # the protocol's RMSD acceptance threshold, for the figures

    @property
    def real_time_factor(self) -> float:
        return self.duration / self.wall_time if self.wall_time > 0 else float("inf")


class _Track:
    """Stamped poses collected during a run."""

    def __init__(self) -> None:
        self.stamps: list[float] = []
        self.poses: list[tuple[float, float, float]] = []

    def add(self, stamp: float, pose: Pose2) -> None:
        self.stamps.append(stamp)
        self.poses.append((pose.x, pose.y, pose.theta))

    def trajectory(self) -> Trajectory:
        return Trajectory(np.asarray(self.stamps, float), np.asarray(self.poses, float).reshape(-1, 3))


def _as_trajectory(pairs: list[tuple[float, Pose2]]) -> Trajectory:
    track = _Track()
    for stamp, pose in pairs:
        track.add(stamp, pose)
    return track.trajectory()


def run(
    scenario: Scenario,
    seed: int,
    recorder: Recorder | None = None,
    on_step: Callable[[int], None] | None = None,
    frames: FrameSink | None = None,
    view: LiveView | None = None,
) -> RunResult:
    """Run ``scenario`` with ``seed``; ``on_step(step)`` is called after every step (for progress),
    ``frames`` gets a snapshot whenever it says one is due, ``view`` shows the run live."""
    started, started_cpu = time.perf_counter(), time.process_time()
    world = World(scenario, seed)
    bus = InProcessBus(scenario.faults.drop_probability, scenario.faults.latency, seed)
    own_frames = scenario.protocol.frames == "unknown"
    origins = [world.initial_pose(rid) if own_frames else Pose2(0.0, 0.0, 0.0) for rid in range(len(scenario.robots))]
    nodes = [
        SwarmNode(rid, scenario.node_config(rid), bus.endpoint(rid), origins[rid].inverse().compose(world.initial_pose(rid)))
        for rid in range(len(scenario.robots))
    ]
    met: list[dict[int, float]] = [{} for _ in nodes]
    feed = None if view is None else RunFeed(view, f"{scenario.name} seed {seed}", world.names, nodes, scenario.steps)
    truth = [_Track() for _ in nodes]
    odometry = [_Track() for _ in nodes]
    removed_at: dict[int, int] = {}
    removals: dict[int, list[int]] = {}
    for rid, step in scenario.removals.items():
        removals.setdefault(step, []).append(rid)

    def ticks() -> Iterator[Tick]:
        while not world.done:
            for rid in removals.get(world.steps_done + 1, ()):
                world.remove_robot(rid)
                nodes[rid].close()
                removed_at[rid] = world.steps_done + 1
            step = world.step()
            inputs: list[tuple[int, Odometry | Scan]] = []
            for obs in step.observations:
                if recorder is not None:
                    recorder.add(world.names[obs.robot_id], obs.odometry, obs.scan, world.true_pose(obs.robot_id))
                inputs.append((obs.robot_id, obs.odometry))
                if obs.scan is not None:
                    inputs.append((obs.robot_id, obs.scan))
                inputs.extend((obs.robot_id, sighting) for sighting in obs.sightings)
                for peer in obs.sees:
                    met[obs.robot_id].setdefault(peer, step.stamp)
            seeing = [obs.robot_id for obs in step.observations if obs.sees]
            yield Tick(step.stamp, inputs, lambda seeing=seeing: seeing)
            if recorder is not None:
                record_maps(step.stamp, [obs.robot_id for obs in step.observations])
            if frames is not None and frames.due(step.stamp):
                frames.add(
                    step.stamp,
                    [world.true_pose(rid) for rid in range(len(nodes))],
                    [node.pose for node in nodes],
                    [node.global_map for node in nodes],
                )
            if on_step is not None:
                on_step(step.step)
            if feed is not None:
                feed.update(step.step, step.stamp)

    def record_maps(stamp: float, rids: list[int]) -> None:
        for rid in rids:
            recorder.add_maps(world.names[rid], stamp, nodes[rid].local_map, nodes[rid].global_map)

    def on_pose(rid: int, scan: Scan, pose: Pose2) -> None:
        truth[rid].add(scan.stamp, world.true_pose(rid))
        odometry[rid].add(scan.stamp, world.odometry_pose(rid))
        if recorder is not None:
            recorder.add_estimate(world.names[rid], scan.stamp, pose, nodes[rid].pose_covariance())

    drive(nodes, bus, ticks(), on_pose)
    for rid, node in enumerate(nodes):
        if rid not in removed_at:
            node.refresh_local_map(world.time)  # the maps as they stand at the end, not up to 2 s old
    if recorder is not None:
        record_maps(world.time, [rid for rid in range(len(nodes)) if rid not in removed_at])
    if feed is not None:
        feed.finish()
    robots = [
        RobotRun(
            robot_id=rid,
            name=world.names[rid],
            slam_enabled=node.mapping,
            removed_at_step=removed_at.get(rid),
            local_map=node.local_map,
            global_map=node.global_map,
            estimate=_as_trajectory(node.trajectory()),
            truth=truth[rid].trajectory(),
            odometry=odometry[rid].trajectory(),
            protocol=node.protocol_stats(),
            slam=node.summary() if node.mapping else None,
            blocked_steps=int(world.fleet.blocked_steps[rid]),
            frame_origin=origins[rid],
            met=met[rid],
        )
        for rid, node in enumerate(nodes)
    ]
    for node in nodes:
        node.close()
    return RunResult(
        scenario=scenario.name,
        seed=seed,
        settings={"swarm": scenario.swarm.model_dump(), "faults": scenario.faults.model_dump()},
        steps=scenario.steps,
        duration=scenario.duration,
        wall_time=time.perf_counter() - started,
        cpu_time=time.process_time() - started_cpu,
        robots=robots,
        truth_map=world.arena.truth_map(scenario.grid.resolution),
        rooms=[room.vertices_array() for room in scenario.arena.rooms],
        bus={"published": bus.published, "delivered": bus.delivered, "dropped": bus.dropped},
        threshold=scenario.protocol.threshold,
    )
