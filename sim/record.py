"""Recording a simulated run: CARMEN logs and a ROS 2 bag (MCAP) that Foxglove and RViz open.

Per run directory::

    <robot>.clf            CARMEN: ODOM lines and 360° RAWLASER1 lines (10 Hz), for `graphslam map`
    bag/                   one ROS 2 bag in MCAP storage (topics below), for `graphslam map|swarm`,
                           Foxglove and RViz
    initial_poses.yaml     robot -> [x, y, theta], which `graphslam swarm` picks up

The bag follows ROS conventions. Frames (REP 105): ``map`` is the shared world
frame; per robot ``rvrN/odom`` (its wheel odometry; it starts at the known
initial pose, so ``map → rvrN/odom`` is the identity until SLAM corrects it),
``rvrN/base_link`` and ``rvrN/laser`` (the lidar, at the robot's centre).
Topics:

    /tf                    rvrN/odom → rvrN/base_link at every odometry sample; map → rvrN/odom
                           (SLAM estimate ∘ odometry⁻¹) at every SLAM pose
    /tf_static             rvrN/base_link → rvrN/laser (transient local, as robot_state_publisher does)
    /rvrN/scan             sensor_msgs/LaserScan in rvrN/laser: +inf for no return (REP 117),
                           NaN for a dropped or too-close beam
    /rvrN/odom             nav_msgs/Odometry, pose covariance from the engine's odometry noise model
                           (slam.backend.odometry_sigma_*_per_*), accumulated along the path
    /rvrN/pose             geometry_msgs/PoseWithCovarianceStamped in map: the SLAM estimate, with
                           iSAM2's marginal covariance of the newest keyframe
    /rvrN/ground_truth     geometry_msgs/PoseStamped in map: the true pose
    /rvrN/map              nav_msgs/OccupancyGrid in map: the local map at each update (trinary, as
                           map_server publishes our map.yaml; transient local, as map_server offers it)
    /rvrN/global_map       the same for the global map (grey: map_server's scale mode, see
                           occupancy.occupancy_grid)

CARMEN has no +inf, so there no return is written as the lidar's maximum range,
which the reader treats as "no return" too.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO

import numpy as np
import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer

from common.types import Odometry, Pose2, Scan
from graphslam.backend import odometry_sigmas
from occupancy.map_image import MapImage
from sim import ros_messages as ros
from sim.scenario import Scenario

HOSTNAME = "sim"
MAP_FRAME = "map"
_NEVER = QosTime(sec=0, nsec=0)
#: /tf_static and the maps are latched, as robot_state_publisher and map_server offer them: a player
#: hands the last one to late subscribers, and RViz's Map display (transient local) accepts them
LATCHED = Qos(
    QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
    _NEVER, _NEVER, QosLiveliness.AUTOMATIC, _NEVER, False,
)


def carmen_odom(odom: Odometry) -> str:
    p = odom.pose
    return f"ODOM {p.x:.6f} {p.y:.6f} {p.theta:.6f} 0 0 0 {odom.stamp:.6f} {HOSTNAME} {odom.stamp:.6f}"


def carmen_rawlaser(scan: Scan) -> str:
    """A RAWLASER1 line: laser_type start_angle fov resolution max_range accuracy remission_mode n r.. 0 stamps."""
    ranges = np.asarray(scan.ranges, dtype=float)
    ranges = np.where(np.isfinite(ranges), ranges, scan.range_max)
    n = len(ranges)
    head = f"RAWLASER1 0 {scan.angle_min:.9f} {scan.angle_increment * n:.9f} {scan.angle_increment:.9f} {scan.range_max:.3f} 0.01 0 {n}"
    body = " ".join(["%.3f"] * n) % tuple(ranges.tolist())  # one format call: 2.5x faster than one per beam
    return f"{head} {body} 0 {scan.stamp:.6f} {HOSTNAME} {scan.stamp:.6f}"


def frames(robot: str) -> tuple[str, str, str]:
    """A robot's odometry, body and lidar frames (REP 105, one namespace per robot)."""
    return f"{robot}/odom", f"{robot}/base_link", f"{robot}/laser"


class _RobotTrack:
    """What the recorder keeps of one robot between messages."""

    def __init__(self) -> None:
        self.odometry: Odometry | None = None
        self.variance = np.zeros(3)  # accumulated odometry variance: x, y, theta
        self.local: MapImage | None = None
        self.global_: MapImage | None = None


class Recording:
    """A ``sim.runner.Recorder`` streaming every robot's sensors, estimates and maps to CARMEN logs and a bag."""

    def __init__(self, scenario: Scenario, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        bag = self.directory / "bag"
        if bag.exists():
            raise FileExistsError(f"{bag}: a recording is already there")
        self._noise = scenario.slam.backend
        self._ros = ros.RosMessages()
        self._bag = Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP)
        self._bag.open()
        self._connections: dict[str, object] = {}
        self._carmen: dict[str, IO[str]] = {}
        self._tracks: dict[str, _RobotTrack] = {}
        names = [r.name for r in scenario.robots]
        for name in names:
            f = (self.directory / f"{name}.clf").open("w")
            f.write(f"# CARMEN log of simulated robot {name}, scenario {scenario.name}\n")
            self._carmen[name] = f
            self._tracks[name] = _RobotTrack()
        static = [(frames(name)[1], frames(name)[2], Pose2(0.0, 0.0, 0.0)) for name in names]
        self._write("/tf_static", ros.TF, 0.0, self._ros.tf(0.0, static), qos=LATCHED)
        poses = {r.name: [float(v) for v in r.pose] for r in scenario.robots}
        (self.directory / "initial_poses.yaml").write_text(yaml.safe_dump(poses, sort_keys=False))

    # --- what the runner hands over -------------------------------------------------
    def add(self, robot: str, odometry: Odometry, scan: Scan | None, truth: Pose2 | None = None) -> None:
        """One step's odometry (and sweep) of ``robot``, with its true pose."""
        track = self._tracks[robot]
        odom_frame, base_frame, laser_frame = frames(robot)
        log = self._carmen[robot]
        log.write(carmen_odom(odometry) + "\n")
        if track.odometry is None:  # odometry starts at the initial pose, in the world frame
            self._write("/tf", ros.TF, odometry.stamp, self._ros.tf(odometry.stamp, [(MAP_FRAME, odom_frame, Pose2(0.0, 0.0, 0.0))]))
        else:
            track.variance += odometry_sigmas(self._noise, track.odometry.pose.between(odometry.pose), floors=False) ** 2
        track.odometry = odometry
        covariance = np.diag(track.variance)
        self._write(f"/{robot}/odom", ros.ODOMETRY, odometry.stamp,
                    self._ros.odometry(odometry.stamp, odometry.pose, odom_frame, base_frame, covariance))
        self._write("/tf", ros.TF, odometry.stamp, self._ros.tf(odometry.stamp, [(odom_frame, base_frame, odometry.pose)]))
        if truth is not None:
            self._write(f"/{robot}/ground_truth", ros.POSE, odometry.stamp, self._ros.pose_stamped(odometry.stamp, MAP_FRAME, truth))
        if scan is not None:
            log.write(carmen_rawlaser(scan) + "\n")
            self._write(f"/{robot}/scan", ros.SCAN, scan.stamp, self._ros.scan(scan, laser_frame))

    def add_estimate(self, robot: str, stamp: float, pose: Pose2, covariance: np.ndarray | None) -> None:
        """A SLAM pose (covariance in the keyframe's frame, or None): /rvrN/pose and the map → odom correction."""
        world = None if covariance is None else ros.to_parent_frame(pose, covariance)
        self._write(f"/{robot}/pose", ros.POSE_COVARIANCE, stamp, self._ros.pose_with_covariance(stamp, MAP_FRAME, pose, world))
        odometry = self._tracks[robot].odometry
        if odometry is not None:
            correction = pose.compose(odometry.pose.inverse())
            self._write("/tf", ros.TF, stamp, self._ros.tf(stamp, [(MAP_FRAME, frames(robot)[0], correction)]))

    def add_maps(self, robot: str, stamp: float, local_map: MapImage | None, global_map: MapImage | None) -> None:
        """The robot's maps now; written when they changed since the last call."""
        track = self._tracks[robot]
        if local_map is not None and local_map is not track.local:
            grid = self._ros.occupancy_grid(stamp, MAP_FRAME, local_map, "trinary")
            self._write(f"/{robot}/map", ros.GRID, stamp, grid, qos=LATCHED)
        if global_map is not None and global_map is not track.global_:
            grid = self._ros.occupancy_grid(stamp, MAP_FRAME, global_map, "scale")
            self._write(f"/{robot}/global_map", ros.GRID, stamp, grid, qos=LATCHED)
        track.local, track.global_ = local_map, global_map

    def close(self) -> None:
        for f in self._carmen.values():
            f.close()
        self._bag.close()

    # --- internals ------------------------------------------------------------------
    def _write(self, topic: str, msgtype: str, stamp: float, message, qos: Qos | None = None) -> None:
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._bag.add_connection(
                topic, msgtype, typestore=self._ros.store, offered_qos_profiles=[qos] if qos is not None else ()
            )
            self._connections[topic] = connection
        self._bag.write(connection, round(stamp * 1e9), self._ros.serialize(message, msgtype))
