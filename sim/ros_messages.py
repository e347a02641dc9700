"""The ROS 2 messages a recording holds, built and CDR-serialised with rosbags' Humble typestore.

Planar poses become 3-D poses with z = 0 and a yaw quaternion. Covariances are
ROS's row-major 6×6 over (x, y, z, roll, pitch, yaw) in the message's frame;
the planar robot's z, roll and pitch are exactly 0, so their rows stay 0.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from common.types import Pose2, Scan
from occupancy.map_image import MapImage
from occupancy.occupancy_grid import occupancy_cells

SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
POSE = "geometry_msgs/msg/PoseStamped"
POSE_COVARIANCE = "geometry_msgs/msg/PoseWithCovarianceStamped"
GRID = "nav_msgs/msg/OccupancyGrid"

_PLANAR = (0, 1, 5)  # x, y, yaw in the 6×6 covariance


def planar_covariance(covariance: np.ndarray | None) -> np.ndarray:
    """A 3×3 (x, y, theta) covariance as ROS's 36 values; None (not known) as ``-1`` first, the ROS convention."""
    out = np.zeros((6, 6))
    if covariance is None:
        out[0, 0] = -1.0
    else:
        out[np.ix_(_PLANAR, _PLANAR)] = covariance
    return out.reshape(36)


def to_parent_frame(pose: Pose2, covariance: np.ndarray) -> np.ndarray:
    """A covariance in the body frame of ``pose`` (GTSAM's tangent space) rotated into the parent frame."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rotation @ covariance @ rotation.T


class RosMessages:
    def __init__(self) -> None:
        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self._t = self.store.types

    def serialize(self, message: Any, msgtype: str) -> bytes:
        return self.store.serialize_cdr(message, msgtype)

    def header(self, stamp: float, frame: str):
        sec = math.floor(stamp)
        nanosec = min(round((stamp - sec) * 1e9), 999_999_999)
        return self._t["std_msgs/msg/Header"](stamp=self._t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame)

    def pose(self, pose: Pose2):
        t = self._t
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(pose.x), y=float(pose.y), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(pose.theta / 2), w=math.cos(pose.theta / 2)),
        )

    def scan(self, scan: Scan, frame: str):
        """REP 117: +inf for no return stays; a dropped or too-close beam (0 from the lidar) is NaN, invalid."""
        ranges = np.asarray(scan.ranges, dtype=np.float32).copy()
        with np.errstate(invalid="ignore"):
            ranges[~np.isinf(ranges) & (ranges < scan.range_min)] = np.nan
        n = len(ranges)
        return self._t[SCAN](
            header=self.header(scan.stamp, frame),
            angle_min=float(scan.angle_min),
            angle_max=float(scan.angle_min + scan.angle_increment * (n - 1)),
            angle_increment=float(scan.angle_increment),
            time_increment=0.0,
            scan_time=0.1,
            range_min=float(scan.range_min),
            range_max=float(scan.range_max),
            ranges=ranges,
            intensities=np.zeros(0, dtype=np.float32),
        )

    def odometry(self, stamp: float, pose: Pose2, frame: str, child: str, covariance: np.ndarray):
        t = self._t
        zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return t[ODOMETRY](
            header=self.header(stamp, frame),
            child_frame_id=child,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(pose), covariance=planar_covariance(covariance)),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=planar_covariance(None)
            ),
        )

    def tf(self, stamp: float, edges: list[tuple[str, str, Pose2]]):
        """A TFMessage of ``(parent, child, child pose in parent)`` edges."""
        t = self._t
        transforms = [
            t["geometry_msgs/msg/TransformStamped"](
                header=self.header(stamp, parent),
                child_frame_id=child,
                transform=t["geometry_msgs/msg/Transform"](
                    translation=t["geometry_msgs/msg/Vector3"](x=float(p.x), y=float(p.y), z=0.0),
                    rotation=self.pose(p).orientation,
                ),
            )
            for parent, child, p in edges
        ]
        return t[TF](transforms=transforms)

    def pose_stamped(self, stamp: float, frame: str, pose: Pose2):
        return self._t[POSE](header=self.header(stamp, frame), pose=self.pose(pose))

    def pose_with_covariance(self, stamp: float, frame: str, pose: Pose2, covariance: np.ndarray | None):
        t = self._t
        return t[POSE_COVARIANCE](
            header=self.header(stamp, frame),
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(pose), covariance=planar_covariance(covariance)),
        )

    def occupancy_grid(self, stamp: float, frame: str, image: MapImage, mode: str):
        t = self._t
        header = self.header(stamp, frame)
        info = t["nav_msgs/msg/MapMetaData"](
            map_load_time=header.stamp,
            resolution=float(image.resolution),
            width=image.width,
            height=image.height,
            origin=self.pose(Pose2(image.origin_x, image.origin_y, 0.0)),
        )
        return t[GRID](header=header, info=info, data=occupancy_cells(image, mode).reshape(-1))
