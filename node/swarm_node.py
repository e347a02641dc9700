"""One swarm member: its pose source, its local map and its protocol agent, wired together.

The simulator, the multi-robot log replay and the on-robot runtime all run this
class per robot and use nothing beneath it, so the three share one pipeline:
odometry and scans in → pose shared on the pose topic → local map
re-rasterised every ``map_update_interval`` → global map published when another
robot is perceived.

``swarm.pose_source`` picks where poses come from: the graph SLAM, raw wheel
odometry (a baseline), or ``off`` – SLAM down (thesis experiment 3): no local
map, the robot shares its dead-reckoned pose and relays ``G = R``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from common.pose_history import PoseHistory
from common.types import Odometry, Pose2, Scan, Sighting
from exchange import SwarmAgent
from exchange.transport import Transport
from graphslam.dead_reckoning import DeadReckoning
from graphslam.slam import GraphSlam, Keyframe
from node.config import NodeConfig
from node.local_map import LocalMapper
from occupancy.map_image import MapImage

#: odometry samples kept for the pose at a sighting's stamp (the RVR reports at about 20 Hz: 2.5 s)
ODOMETRY_HISTORY = 50


class PoseSource(Protocol):
    """What the node needs of a pose estimator (``GraphSlam`` and ``DeadReckoning`` are two)."""

    keyframes: list[Keyframe]

    @property
    def pose(self) -> Pose2: ...

    def add_odometry(self, odom: Odometry) -> None: ...

    def add_scan(self, scan: Scan) -> Pose2 | None: ...

    def keyframe_pose(self, k: int) -> Pose2: ...

    def keyframe_poses(self) -> list[Pose2]: ...

    def keyframe_pose_array(self) -> np.ndarray: ...

    def pose_covariance(self) -> np.ndarray | None: ...

    def trajectory(self) -> list[tuple[float, Pose2]]: ...

    def finish(self) -> None: ...

    def summary(self) -> dict: ...


class SwarmNode:
    def __init__(
        self, robot_id: int, config: NodeConfig, transport: Transport, initial_pose: Pose2,
        clock: Callable[[], float] | None = None,
    ) -> None:
        """``clock``: the robot's own clock when its peers run on other machines (``exchange.SwarmAgent``)."""
        self.robot_id = robot_id
        self.config = config
        source = config.swarm.pose_source
        self._source: PoseSource = (
            GraphSlam(config.slam, initial_pose) if source == "slam" else DeadReckoning(config.slam.frontend, initial_pose)
        )
        # with SLAM off there is no local map: the robot only shares its pose and relays
        self._mapper = LocalMapper(config.grid, config.swarm.map_scan_spacing) if source != "off" else None
        self._agent = SwarmAgent(robot_id, config.protocol, transport, config.grid.resolution, clock)
        self._scans = 0
        self._last_publish: float | None = None
        self._last_odometry: Odometry | None = None
        self._anchor: tuple[Pose2, Odometry | None] = (initial_pose, None)  # last pose and the odometry then
        self._odometry = PoseHistory(ODOMETRY_HISTORY, max_gap=1.0)  # recent odometry, for the pose at a sighting

    # --- state ----------------------------------------------------------------------
    @property
    def mapping(self) -> bool:
        """Whether this robot builds a local map (its pose source is not ``off``)."""
        return self._mapper is not None

    @property
    def pose(self) -> Pose2:
        """The robot's current pose estimate in its world frame (the swarm's, or its own with ``frames: unknown``)."""
        return self._source.pose

    @property
    def local_map(self) -> MapImage | None:
        return self._agent.local_map

    @property
    def global_map(self) -> MapImage | None:
        return self._agent.global_map

    @property
    def keyframe_count(self) -> int:
        return len(self._source.keyframes)

    @property
    def peers(self) -> list[int]:
        """Robots whose pose this robot has heard."""
        return self._agent.peers

    def trajectory(self) -> list[tuple[float, Pose2]]:
        """Every fed scan's pose estimate, ``(stamp, pose)``."""
        return self._source.trajectory()

    def pose_covariance(self) -> np.ndarray | None:
        """The pose source's covariance of its newest keyframe (x, y, theta, keyframe frame), if it has one."""
        return self._source.pose_covariance()

    def maps_received_accepted(self) -> tuple[int, int]:
        """Map messages received and accepted so far: cheap enough for a status line."""
        sources = list(self._agent.stats.per_source.values())  # one C-level copy, safe against transport threads
        return sum(s.received for s in sources), sum(s.accepted for s in sources)

    def protocol_stats(self) -> dict:
        """The agent's statistics (``exchange.AgentStats.to_dict``), taken under its lock."""
        return self._agent.stats_snapshot()

    def summary(self) -> dict:
        """The pose source's summary (scans, keyframes, factors...) and the local-map rebuilds."""
        summary = {"pose_source": self.config.swarm.pose_source, **self._source.summary()}
        if self._mapper is not None:
            summary["local_map_rebuilds"] = self._mapper.rebuilds
            summary["local_map_scans_between_keyframes"] = self._mapper.scans_between
        return summary

    # --- input ----------------------------------------------------------------------
    def add_odometry(self, odom: Odometry) -> None:
        self._source.add_odometry(odom)
        self._last_odometry = odom
        self._odometry.add(odom.stamp, odom.pose)
        if self._anchor[1] is None:  # no scan pose yet: the odometry counts from its first sample
            self._anchor = (self._anchor[0], odom)

    def add_scan(self, scan: Scan) -> Pose2 | None:
        """Feed one scan (every ``slam_every``-th reaches the pose source); shares the new pose and
        refreshes the local map when due. None when the scan was skipped or dropped."""
        self._scans += 1
        if (self._scans - 1) % self.config.swarm.slam_every:
            return None
        pose = self._source.add_scan(scan)
        if pose is None:
            return None
        self._anchor = (pose, self._last_odometry)
        if self._mapper is not None:
            self._mapper.add_scan(self._source, scan, pose)
        self._agent.set_pose(scan.stamp, pose.x, pose.y, pose.theta)
        if self._agent.local_map_due(scan.stamp):
            self.refresh_local_map(scan.stamp)
        return pose

    def sight(self, sighting: Sighting) -> None:
        """The camera sees another robot: where it is, for the frame alignment of ``protocol.frames: unknown``.

        The camera's frame was taken a little before it is handed over: the robot's own pose is taken at the
        sighting's stamp, through the odometry, when the odometry brackets it.
        """
        self._agent.add_sighting(sighting, self._dead_reckoned(self._odometry.at(sighting.stamp)))

    def coast(self, stamp: float) -> Pose2:
        """No scans are coming (lidar down): share the last pose moved on by the wheel odometry since."""
        pose = self._dead_reckoned()
        self._agent.set_pose(stamp, pose.x, pose.y, pose.theta)
        return pose

    def refresh_local_map(self, stamp: float) -> None:
        local = self._mapper.update(self._source) if self._mapper is not None else None
        self._agent.set_local_map(stamp, local)

    def perceive(self, stamp: float) -> bool:
        """Another robot is in view: publish ``G`` (at most once per ``publish_interval``)."""
        if self._last_publish is not None and stamp - self._last_publish < self.config.swarm.publish_interval:
            return False
        sent = self._agent.perceive(stamp)
        if sent:
            self._last_publish = stamp
        return sent

    def _dead_reckoned(self, odometry: Pose2 | None = None) -> Pose2:
        """The last pose estimate moved on by the wheel odometry since: the pose now (or where the odometry
        read ``odometry``), between SLAM updates."""
        pose, since = self._anchor
        if since is None:  # no odometry yet
            return pose
        return pose.compose(since.pose.between(odometry if odometry is not None else self._last_odometry.pose))

    # --- end ------------------------------------------------------------------------
    def finish(self, stamp: float) -> None:
        """Final optimisation, then the local map as it stands now (not up to ``map_update_interval`` old)."""
        self._source.finish()
        if self._source.keyframes:
            self.refresh_local_map(stamp)

    def close(self) -> None:
        self._agent.close()
