"""The simulated world: an arena and its robots, advanced one ``dt`` at a time.

Each step every active robot reads its proximity sensors, the random walk
picks its body twist, and the fleet moves (blocked robots stay put while their
odometry counts). The step then reports, per robot, the odometry, a lidar scan
when one is due at the lidar rate, and the robots its camera perceives.

Randomness comes from one seeded ``numpy`` Generator split into independent
streams for behaviour, wheels, lidar and camera, so the same seed gives the same run
and changing, say, the lidar noise leaves the trajectories unchanged.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from common.raycast import Occluders
from common.types import Odometry, Pose2, Scan, Sighting
from node.behaviour import RandomWalk
from sim.camera import in_view, sight
from sim.lidar import Lidar
from sim.proximity import ProximitySensors
from sim.robot import Fleet
from sim.scenario import Scenario


class WorldError(RuntimeError):
    """A world used wrongly (unknown robot, stepping past the end...)."""


@dataclass(frozen=True, eq=False)
class RobotObservation:
    """What one robot's own sensors delivered on one step."""

    robot_id: int
    odometry: Odometry
    scan: Scan | None  # None when no sweep completed on this step
    sees: tuple[int, ...]  # ids of the robots the camera perceives
    sightings: tuple[Sighting, ...] = ()  # their noisy range and bearing, one per robot seen


@dataclass(frozen=True, eq=False)
class WorldStep:
    step: int  # 1-based index of the step just made
    stamp: float  # simulated time after the step (s)
    observations: tuple[RobotObservation, ...]  # one per active robot, by id


class World:
    def __init__(self, scenario: Scenario, seed: int = 0) -> None:
        self.scenario = scenario
        self.seed = seed
        self.arena = scenario.build_arena()
        self.names = tuple(r.name for r in scenario.robots)
        behaviour_rng, wheel_rng, lidar_rng, self._camera_rng = np.random.default_rng(seed).spawn(4)
        self.fleet = Fleet(scenario.robot, scenario.initial_poses, wheel_rng)
        self.proximity = ProximitySensors(scenario.proximity, scenario.robot)
        self.behaviour = RandomWalk(scenario.behaviour, len(self.fleet), self.proximity.angles, behaviour_rng)
        self.lidar = Lidar(scenario.lidar, lidar_rng)
        self.steps_done = 0
        self._occluders: Occluders | None = None  # walls + bodies at the current poses
        self._scan_period = 1.0 / scenario.lidar.rate
        self._next_scan = self._scan_period

    # --- state ----------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.steps_done * self.scenario.dt

    @property
    def done(self) -> bool:
        return self.steps_done >= self.scenario.steps

    @property
    def active_ids(self) -> tuple[int, ...]:
        return tuple(int(i) for i in np.flatnonzero(self.fleet.active))

    def initial_pose(self, robot_id: int) -> Pose2:
        return Pose2(*self.scenario.robots[self._check(robot_id)].pose)

    def true_pose(self, robot_id: int) -> Pose2:
        return Pose2(*self.fleet.true_poses[self._check(robot_id)])

    def odometry_pose(self, robot_id: int) -> Pose2:
        return Pose2(*self.fleet.odometry_poses[self._check(robot_id)])

    def remove_robot(self, robot_id: int) -> None:
        """Take a robot out of the world: it stops, and nobody senses or hits it any more."""
        self.fleet.active[self._check(robot_id)] = False
        self._occluders = None

    def _current_occluders(self) -> Occluders:
        if self._occluders is None:
            self._occluders = self.arena.occluders.with_bodies(**self.fleet.bodies())
        return self._occluders

    def _check(self, robot_id: int) -> int:
        if not 0 <= robot_id < len(self.fleet):
            raise WorldError(f"no robot {robot_id} (the world has {len(self.fleet)})")
        return robot_id

    # --- stepping -------------------------------------------------------------------
    def step(self) -> WorldStep:
        if self.done:
            raise WorldError(f"scenario {self.scenario.name!r} ends after {self.scenario.steps} steps")
        dt = self.scenario.dt
        fleet = self.fleet
        ids = np.flatnonzero(fleet.active)

        speed = np.zeros(len(fleet))
        turn_rate = np.zeros(len(fleet))
        proximity = np.full((len(fleet), self.proximity.config.count), np.inf)
        proximity[ids] = self.proximity.read(fleet.true_poses[ids], ids, self._current_occluders())
        speed[ids], turn_rate[ids] = (c[ids] for c in self.behaviour.command(proximity, dt))
        fleet.step(self.arena, speed, turn_rate, dt)
        self._occluders = None

        self.steps_done += 1
        stamp = self.time
        scans: list[Scan | None] = [None] * len(ids)
        if stamp >= self._next_scan - 1e-9 * dt:  # at most one sweep per step
            while self._next_scan <= stamp + 1e-9 * dt:
                self._next_scan += self._scan_period
            scans = self.lidar.sweep(stamp, fleet.true_poses[ids], ids, self._current_occluders())
        seen = in_view(self.scenario.camera, self.arena, fleet.true_poses[ids])
        sighted = sight(self.scenario.camera, seen, fleet.true_poses[ids], ids, stamp, self._camera_rng)
        observations = tuple(
            RobotObservation(
                int(rid),
                Odometry(stamp, Pose2(*fleet.odometry_poses[rid])),
                scans[k],
                tuple(int(j) for j in ids[np.flatnonzero(seen[k])]),
                tuple(sighted[k]),
            )
            for k, rid in enumerate(ids)
        )
        return WorldStep(self.steps_done, stamp, observations)

    def run(self) -> Iterator[WorldStep]:
        """Every remaining step of the scenario."""
        while not self.done:
            yield self.step()
