"""Recording a simulated run's raw sensor streams, as the project's log readers read them back.

Per run directory::

    <robot>.clf            CARMEN: ODOM lines and 360° RAWLASER1 lines (10 Hz), for `graphslam map`
    bag/                   one ROS 2 bag: /<robot>/scan (sensor_msgs/LaserScan), /<robot>/odom (nav_msgs/Odometry)
    initial_poses.yaml     robot -> [x, y, theta], for `graphslam swarm --initial-poses`

Scans are written as the lidar gave them: 0 for a dropped beam (below
``range_min``, so unusable), +inf for no return (REP-117); CARMEN has no +inf, so
no return is written as the lidar's maximum range, which the reader treats as
"no return" too. Odometry is in the shared world frame (the known initial pose).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import IO

import numpy as np
import yaml

from common.types import Odometry, Scan
from sim.scenario import Scenario

HOSTNAME = "sim"


def carmen_odom(odom: Odometry) -> str:
    p = odom.pose
    return f"ODOM {p.x:.6f} {p.y:.6f} {p.theta:.6f} 0 0 0 {odom.stamp:.6f} {HOSTNAME} {odom.stamp:.6f}"


def carmen_rawlaser(scan: Scan) -> str:
    """A RAWLASER1 line: laser_type start_angle fov resolution max_range accuracy remission_mode n r.. 0 stamps."""
    ranges = np.asarray(scan.ranges, dtype=float)
    ranges = np.where(np.isfinite(ranges), ranges, scan.range_max)
    n = len(ranges)
    head = f"RAWLASER1 0 {scan.angle_min:.9f} {scan.angle_increment * n:.9f} {scan.angle_increment:.9f} {scan.range_max:.3f} 0.01 0 {n}"
    body = " ".join(f"{r:.3f}" for r in ranges)
    return f"{head} {body} 0 {scan.stamp:.6f} {HOSTNAME} {scan.stamp:.6f}"


class Recording:
    """A ``sim.runner.Recorder`` that streams every robot's odometry and scans to CARMEN logs and a ROS 2 bag."""

    def __init__(self, scenario: Scenario, directory: str | Path) -> None:
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import Stores, get_typestore

        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        bag = self.directory / "bag"
        if bag.exists():
            raise FileExistsError(f"{bag}: a recording is already there")
        self._store = get_typestore(Stores.ROS2_HUMBLE)
        self._bag = Writer(bag, version=8)
        self._bag.open()
        self._carmen: dict[str, IO[str]] = {}
        self._topics: dict[str, tuple] = {}
        names = [r.name for r in scenario.robots]
        for name in names:
            f = (self.directory / f"{name}.clf").open("w")
            f.write(f"# CARMEN log of simulated robot {name}, scenario {scenario.name}\n")
            self._carmen[name] = f
            self._topics[name] = (
                self._bag.add_connection(f"/{name}/scan", "sensor_msgs/msg/LaserScan", typestore=self._store),
                self._bag.add_connection(f"/{name}/odom", "nav_msgs/msg/Odometry", typestore=self._store),
            )
        poses = {r.name: [float(v) for v in r.pose] for r in scenario.robots}
        (self.directory / "initial_poses.yaml").write_text(yaml.safe_dump(poses, sort_keys=False))

    def add(self, robot: str, odometry: Odometry, scan: Scan | None) -> None:
        log = self._carmen[robot]
        scan_conn, odom_conn = self._topics[robot]
        log.write(carmen_odom(odometry) + "\n")
        self._write(odom_conn, odometry.stamp, self._odometry_msg(odometry), "nav_msgs/msg/Odometry")
        if scan is not None:
            log.write(carmen_rawlaser(scan) + "\n")
            self._write(scan_conn, scan.stamp, self._scan_msg(robot, scan), "sensor_msgs/msg/LaserScan")

    def close(self) -> None:
        for f in self._carmen.values():
            f.close()
        self._bag.close()

    # --- ROS messages ---------------------------------------------------------------
    def _write(self, connection, stamp: float, message, msgtype: str) -> None:
        self._bag.write(connection, int(round(stamp * 1e9)), self._store.serialize_cdr(message, msgtype))

    def _header(self, stamp: float, frame: str):
        t = self._store.types
        sec = int(math.floor(stamp))
        return t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((stamp - sec) * 1e9)) % 1_000_000_000),
            frame_id=frame,
        )

    def _scan_msg(self, robot: str, scan: Scan):
        n = len(scan.ranges)
        return self._store.types["sensor_msgs/msg/LaserScan"](
            header=self._header(scan.stamp, f"{robot}/laser"),
            angle_min=float(scan.angle_min),
            angle_max=float(scan.angle_min + scan.angle_increment * (n - 1)),
            angle_increment=float(scan.angle_increment),
            time_increment=0.0,
            scan_time=0.1,
            range_min=float(scan.range_min),
            range_max=float(scan.range_max),
            ranges=np.asarray(scan.ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )

    def _odometry_msg(self, odometry: Odometry):
        t = self._store.types
        p = odometry.pose
        zeros = np.zeros(36, dtype=np.float64)
        return t["nav_msgs/msg/Odometry"](
            header=self._header(odometry.stamp, "odom"),
            child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=p.x, y=p.y, z=0.0),
                    orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(p.theta / 2), w=math.cos(p.theta / 2)),
                ),
                covariance=zeros,
            ),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](
                    linear=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                ),
                covariance=zeros,
            ),
        )
