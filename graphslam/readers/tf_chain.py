"""The tf chain: the planar pose of one frame in another, kept current from tf messages.

Also the two message readers it shares with the bag reader: stamps in seconds, planar poses.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from common.types import Pose2
from graphslam.trajectory import yaw_from_quaternion


class TfChain:
    """Follows tf messages to keep the planar transform ``parent_frame → child_frame`` current.

    Only the frames between the two are composed (e.g. odom → base_footprint →
    base_link); frame ids are compared without a leading ``/`` (ROS 1 style) and
    without the robot's ``namespace/`` prefix (REP 105 per-robot frames:
    ``rvr0/odom`` is ``odom`` for robot ``rvr0``).
    """

    def __init__(self, parent_frame: str, child_frame: str, namespace: str = "") -> None:
        self._prefix = namespace.strip("/") + "/" if namespace.strip("/") else ""
        self.parent_frame = self._frame(parent_frame)
        self.child_frame = self._frame(child_frame)
        self._edges: dict[str, tuple[str, Pose2]] = {}  # child → (parent, child pose in parent)

    def update(self, transforms: Iterable[Any], *, emit: bool = True) -> tuple[float, Pose2] | None:
        """Take a TFMessage's transforms; the new ``(stamp, pose)`` when they moved the chain."""
        changed: dict[str, float] = {}
        for t in transforms:
            child = self._frame(t.child_frame_id)
            q, p = t.transform.rotation, t.transform.translation
            self._edges[child] = (self._frame(t.header.frame_id), planar_pose(p, q))
            changed[child] = stamp_seconds(t.header.stamp)
        chain = self._chain()
        if not emit or chain is None:
            return None
        stamps = [changed[frame] for frame in chain if frame in changed]
        if not stamps:
            return None
        pose = Pose2(0.0, 0.0, 0.0)
        for frame in reversed(chain):
            pose = pose.compose(self._edges[frame][1])
        return max(stamps), pose

    def _frame(self, frame_id: str) -> str:
        frame = frame_id.lstrip("/")
        return frame[len(self._prefix):] if self._prefix and frame.startswith(self._prefix) else frame

    def _chain(self) -> list[str] | None:
        """Frames from ``child_frame`` up to (not including) ``parent_frame``, None if not connected."""
        chain: list[str] = []
        frame = self.child_frame
        while frame != self.parent_frame:
            if frame not in self._edges or frame in chain:
                return None
            chain.append(frame)
            frame = self._edges[frame][0]
        return chain


def stamp_seconds(stamp: Any) -> float:
    """A ROS ``Time`` (``sec``, ``nanosec``) in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def planar_pose(position: Any, orientation: Any) -> Pose2:
    """x, y and yaw of a 3-D position and quaternion; ``ValueError`` when not finite."""
    q = orientation
    pose = Pose2(float(position.x), float(position.y), float(yaw_from_quaternion(q.x, q.y, q.z, q.w)))
    if not all(math.isfinite(v) for v in (pose.x, pose.y, pose.theta)):
        raise ValueError("pose is not finite")
    return pose
